"""Sub-packages that import their modules on first use (Scientific Python SPEC 1's idea).

``__getattr__, __dir__, __all__ = attach(__name__, {"module": ["name", ...]})`` in a
package's ``__init__`` makes ``package.name`` import ``package.module`` when first read, so
that importing a package (or running ``emostudy --help``) loads nothing heavy.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

__all__ = ["attach"]


def attach(
    package: str, names: dict[str, list[str]]
) -> tuple[Callable[[str], object], Callable[[], list[str]], list[str]]:
    where = {name: module for module, listed in names.items() for name in listed}
    public = sorted(where)

    def __getattr__(name: str) -> object:
        if name in where:
            return getattr(importlib.import_module(f"{package}.{where[name]}"), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__() -> list[str]:
        return public

    return __getattr__, __dir__, public
