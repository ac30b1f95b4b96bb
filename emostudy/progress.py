"""The one shape of a progress callback, and the terminal bar the commands use.

A long loop takes ``progress: Progress | None`` and wraps what it iterates with
``track(items, progress, desc, total)``; the command line passes :func:`tqdm_progress`,
tests and library callers pass nothing.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sized
from typing import TypeVar

__all__ = ["Progress", "track", "tqdm_progress"]

T = TypeVar("T")

Progress = Callable[[Iterable, str, "int | None"], Iterable]
"""``progress(items, desc, total) -> items``: yields the same items, showing how far it is."""


def track(
    items: Iterable[T], progress: Progress | None, desc: str, total: int | None = None
) -> Iterable[T]:
    """``items`` through ``progress`` (when there is one)."""
    if progress is None:
        return items
    if total is None and isinstance(items, Sized):
        total = len(items)
    return progress(items, desc, total)


def tqdm_progress(leave: bool = False) -> Progress:
    """A tqdm bar on stderr per loop (tqdm is imported only when a command asks for one)."""
    import sys

    from tqdm import tqdm

    return lambda items, desc, total: tqdm(
        items, desc=desc, total=total, file=sys.stderr, leave=leave
    )
