"""Compare a computed number with one a reference program printed, to its printed precision."""

from __future__ import annotations

import math


def printed_tolerance(printed: float) -> float:
    """Half a unit in the last printed digit (from the shortest repr), at least 1e-9 relative."""
    s = repr(float(printed))
    mant, _, exp = s.partition("e")
    decimals = len(mant.split(".")[1]) if "." in mant and not mant.endswith(".0") else 0
    tol = 0.5 * 10.0 ** (int(exp or 0) - decimals)
    return max(tol * 1.000001, 1e-9 * abs(printed))


def check(actual: float, printed: float, what: str) -> None:
    assert actual is not None and not math.isnan(actual), f"{what}: we computed nothing"
    tol = printed_tolerance(printed)
    assert abs(actual - printed) <= tol, (
        f"{what}: computed {actual!r}, reference printed {printed!r} (tolerance {tol:.3g})"
    )
