"""What a process loads once and keeps: models, characters, renderers, trackers.

Worker processes of :mod:`emostudy.parallel` run many jobs; each job asks
``per_process(key, make)`` for what it needs and gets the object an earlier job made.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from typing import Any, TypeVar

__all__ = ["per_process", "clear"]

T = TypeVar("T")
_CACHE: dict[Hashable, Any] = {}
_SLOTS: dict[Hashable, Hashable] = {}


def per_process(key: Hashable, make: Callable[[], T], slot: Hashable | None = None) -> T:
    """``make()`` the first time ``key`` is asked for in this process, the same object after.

    With a ``slot``, the slot holds one key at a time: asking for another key of the slot
    drops the old object (for big values, e.g. one take's decoded frames).
    """
    if key not in _CACHE:
        if slot is not None and _SLOTS.get(slot) is not None:
            _CACHE.pop(_SLOTS[slot], None)
        _CACHE[key] = make()
        if slot is not None:
            _SLOTS[slot] = key
    return _CACHE[key]


def clear() -> None:
    """Forget everything (tests)."""
    _CACHE.clear()
    _SLOTS.clear()
