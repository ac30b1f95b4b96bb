"""Assumption checks per design cell: Shapiro–Wilk normality and boxplot outliers."""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np
import pandas as pd
from scipy import stats

from analysis._design import as_factor_list, build_design

__all__ = ["shapiro_by_cell", "outliers_by_cell"]


def _cells(data: pd.DataFrame, dv: str, subject: str, within, between):
    """Yield (levels, subjects, values) per between × within cell, via the shared checks."""
    design = build_design(data, dv=dv, subject=subject, within=within, between=between)
    subjects = np.asarray(design.subjects, dtype=object)
    for g, bcell in enumerate(design.between_cells):
        rows = design.group == g
        for k, wcell in enumerate(itertools.product(*design.within_levels)):
            yield (*bcell, *wcell), subjects[rows], design.Y[rows, k]


def _factors(within, between) -> list[str]:
    return [*as_factor_list(between), *as_factor_list(within)]


def shapiro_by_cell(
    data: pd.DataFrame,
    dv: str,
    subject: str,
    within: str | Sequence[str] = (),
    between: str | Sequence[str] = (),
    alpha: float = 0.05,
) -> pd.DataFrame:
    """Shapiro–Wilk test of ``dv`` in every cell of the design (as R's shapiro.test).

    Returns one row per cell: the factor levels, ``n``, ``W``, ``p`` and ``normal``
    (p > alpha). Cells with fewer than 3 values or no variance get NaN W and p.

    Examples
    --------
    >>> import pandas as pd
    >>> from analysis import shapiro_by_cell
    >>> df = pd.DataFrame({"s": list(range(6)) * 2, "t": ["a"] * 6 + ["b"] * 6,
    ...                    "y": [1, 2, 3, 4, 5, 9, 2, 2, 3, 3, 4, 4]})
    >>> shapiro_by_cell(df, "y", "s", within="t").round(3)   # scipy.stats.shapiro per cell
       t  n      W      p  normal
    0  a  6  0.922  0.523    True
    1  b  6  0.853  0.167    True
    """
    rows = []
    for levels, _, x in _cells(data, dv, subject, within, between):
        if len(x) >= 3 and np.ptp(x) > 0:
            w, p = stats.shapiro(x)
        else:
            w = p = np.nan
        rows.append((*levels, len(x), float(w), float(p), bool(p > alpha)))
    return pd.DataFrame(rows, columns=[*_factors(within, between), "n", "W", "p", "normal"])


def outliers_by_cell(
    data: pd.DataFrame,
    dv: str,
    subject: str,
    within: str | Sequence[str] = (),
    between: str | Sequence[str] = (),
) -> pd.DataFrame:
    """Boxplot outliers per cell: beyond 1.5 IQR (outlier) and 3 IQR (extreme) of the quartiles.

    Quartiles are R's default (type 7), as rstatix::identify_outliers. Returns only the
    flagged values: the factor levels, the subject, the value, ``is_outlier`` and
    ``is_extreme``. An empty frame means no outliers.
    """
    flagged = []
    for levels, subjects, x in _cells(data, dv, subject, within, between):
        q1, q3 = np.percentile(x, [25, 75])
        iqr = q3 - q1
        out = (x < q1 - 1.5 * iqr) | (x > q3 + 1.5 * iqr)
        ext = (x < q1 - 3 * iqr) | (x > q3 + 3 * iqr)
        flagged += [
            (*levels, s, v, True, bool(e))
            for s, v, e in zip(subjects[out], x[out], ext[out], strict=True)
        ]
    return pd.DataFrame(
        flagged, columns=[*_factors(within, between), subject, dv, "is_outlier", "is_extreme"]
    )
