"""Seeded randomness: every random choice of the generator comes from a readable key."""

from __future__ import annotations

import hashlib

import numpy as np

__all__ = ["rng_for"]


def rng_for(*key) -> np.random.Generator:
    """A generator seeded by ``key`` (e.g. ``("ced3d", seed, "nova")``): same key, same
    numbers, on every machine."""
    digest = hashlib.sha256(":".join(map(str, key)).encode()).digest()
    return np.random.default_rng(int.from_bytes(digest[:8], "big"))
