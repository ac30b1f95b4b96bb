"""Long-format data → a subjects × within-cells matrix, validated once for every statistic.

Every analysis function in this package goes through :func:`build_design`, so the input
errors (missing columns, NaN, duplicates, incomplete cells, a between factor that varies
within a subject) are reported the same way everywhere, naming rows and participants.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from emostudy.errors import InputError

__all__ = ["DesignError", "Design", "build_design", "as_factor_list"]


class DesignError(InputError):
    """The data do not fit the requested repeated-measures design."""


def as_factor_list(factors: str | Sequence[str] | None) -> tuple[str, ...]:
    if factors is None:
        return ()
    if isinstance(factors, str):
        return (factors,)
    return tuple(factors)


def _coded(col: pd.Series) -> tuple[np.ndarray, tuple]:
    """(codes, levels): levels in categorical order if declared, else by first appearance."""
    if isinstance(col.dtype, pd.CategoricalDtype):
        codes = col.cat.codes.to_numpy()
        used = np.unique(codes[codes >= 0])
        remap = np.full(len(col.cat.categories), -1)
        remap[used] = np.arange(len(used))
        return remap[codes], tuple(col.cat.categories[used].tolist())
    codes, uniques = pd.factorize(col, sort=False)
    return codes, tuple(uniques.tolist())


def _levels(col: pd.Series) -> tuple:
    return _coded(col)[1]


def _rows(index: Sequence[int] | np.ndarray, limit: int = 8) -> str:
    # Row numbers as a user sees them in a CSV with a header line (first data row = 2).
    shown = ", ".join(str(i + 2) for i in list(index)[:limit])
    more = len(index) - limit
    return shown + (f" (+{more} more)" if more > 0 else "")


@dataclass(frozen=True)
class Design:
    """A validated repeated-measures design.

    ``Y[i, k]`` is subject ``subjects[i]``'s value in within-cell ``k``; cells run in C order
    over ``within`` (the last factor fastest). ``group[i]`` indexes the between-cell of
    subject ``i`` in ``between_cells`` (one tuple of levels per cell, C order).
    """

    dv: str
    subject: str
    within: tuple[str, ...]
    between: tuple[str, ...]
    within_levels: tuple[tuple, ...]
    between_levels: tuple[tuple, ...]
    subjects: tuple
    Y: np.ndarray
    group: np.ndarray
    between_cells: tuple[tuple, ...]
    dropped: tuple = ()

    @property
    def n_subjects(self) -> int:
        return self.Y.shape[0]

    @property
    def n_groups(self) -> int:
        return len(self.between_cells)

    @property
    def group_sizes(self) -> np.ndarray:
        return np.bincount(self.group, minlength=self.n_groups)


def build_design(
    data: pd.DataFrame,
    dv: str,
    subject: str,
    within: str | Sequence[str] | None = None,
    between: str | Sequence[str] | None = None,
    drop_incomplete: bool = False,
    aggregate: bool = False,
) -> Design:
    """Validate long-format ``data`` and reshape it to a :class:`Design`.

    Raises :class:`DesignError` naming the rows or subjects at fault. With
    ``drop_incomplete`` subjects missing a within cell are removed (listed in
    ``Design.dropped``) instead; with ``aggregate`` several rows per subject × cell are
    averaged instead of being an error (use it for repetitions, never to hide duplicates).
    """
    within = as_factor_list(within)
    between = as_factor_list(between)
    df, values = _checked_columns(data, dv, subject, within, between)
    coded = [_coded(df[f]) for f in within]
    within_levels = tuple(lv for _, lv in coded)
    for f, lv in zip(within, within_levels, strict=True):
        if len(lv) < 2:
            raise DesignError(f"within factor '{f}' needs at least 2 levels, has {list(lv)}")
    subj_codes, subj_index = pd.factorize(df[subject], sort=False)
    subjects = subj_index.tolist()  # plain Python values, readable in messages
    Y, keep, dropped = _subject_by_cell(
        df,
        values,
        subject,
        within,
        coded,
        within_levels,
        subj_codes,
        subjects,
        drop_incomplete,
        aggregate,
    )
    between_levels, between_cells, group = _between_groups(df, between, subj_codes, subjects, keep)
    return Design(
        dv=dv,
        subject=subject,
        within=within,
        between=between,
        within_levels=within_levels,
        between_levels=between_levels,
        subjects=tuple(subjects[i] for i in keep),
        Y=Y[keep],
        group=group.astype(np.int64),
        between_cells=between_cells,
        dropped=dropped,
    )


def _checked_columns(data, dv: str, subject: str, within: tuple, between: tuple):
    """The data (with a plain row index) and its numeric ``dv``, once every column is
    there, distinct and filled."""
    if not isinstance(data, pd.DataFrame):
        raise DesignError(f"data must be a pandas DataFrame, got {type(data).__name__}")
    overlap = set(within) & set(between)
    if overlap:
        raise DesignError(f"factor(s) {sorted(overlap)} given as both within and between")
    names = [subject, dv, *within, *between]
    if len(set(names)) != len(names):
        raise DesignError(f"column names must be distinct, got {names}")
    missing = [c for c in names if c not in data.columns]
    if missing:
        raise DesignError(
            f"missing column(s) {missing}; the data have {list(map(str, data.columns))}"
        )
    df = (
        data
        if isinstance(data.index, pd.RangeIndex) and data.index.start == 0 and data.index.step == 1
        else data.reset_index(drop=True)
    )
    values = pd.to_numeric(df[dv], errors="coerce")
    bad = values.isna() | ~np.isfinite(values.to_numpy(dtype=float, na_value=np.nan))
    if bad.any():
        raise DesignError(
            f"column '{dv}' has missing or non-numeric values in row(s) "
            f"{_rows(np.flatnonzero(bad))}"
        )
    keys = [subject, *within, *between]
    na = df[keys].isna().to_numpy()
    if na.any():
        j = int(np.flatnonzero(na.any(axis=0))[0])
        raise DesignError(
            f"column '{keys[j]}' is empty in row(s) {_rows(np.flatnonzero(na[:, j]))}"
        )
    if not within and not between:
        raise DesignError("give at least one within or between factor")
    return df, values


def _subject_by_cell(
    df,
    values,
    subject: str,
    within: tuple,
    coded,
    within_levels,
    subj_codes,
    subjects: list,
    drop_incomplete: bool,
    aggregate: bool,
):
    """Y (subjects × within cells), the complete subjects' rows, and those dropped."""
    n = len(subjects)
    if within:
        cell = np.ravel_multi_index([c for c, _ in coded], [len(lv) for lv in within_levels])
        k = int(np.prod([len(lv) for lv in within_levels]))
    else:
        cell = np.zeros(len(df), dtype=np.int64)
        k = 1

    flat = subj_codes.astype(np.int64) * k + cell
    counts = np.bincount(flat, minlength=n * k)
    dup = counts[flat] > 1
    if dup.any() and not aggregate:
        first = df.loc[dup, [subject, *within]].iloc[0].to_dict()
        raise DesignError(
            f"{int(dup.sum())} rows share a subject and within cell (e.g. {first}) in row(s) "
            f"{_rows(np.flatnonzero(dup))}; there must be one value per subject and cell"
        )
    sums = np.bincount(flat, weights=values.to_numpy(dtype=float), minlength=n * k)
    with np.errstate(invalid="ignore", divide="ignore"):
        Y = (sums / counts).reshape(n, k)
    complete = (counts.reshape(n, k) > 0).all(axis=1)

    dropped: tuple = ()
    if not complete.all():
        incomplete = [subjects[i] for i in np.flatnonzero(~complete)]
        if not drop_incomplete:
            raise DesignError(
                f"{len(incomplete)} subject(s) lack values in some within cells: "
                f"{incomplete[:10]}{' …' if len(incomplete) > 10 else ''}; "
                "use drop_incomplete to remove them"
            )
        dropped = tuple(incomplete)
    keep = np.flatnonzero(complete)
    if len(keep) < 2:
        raise DesignError("fewer than 2 complete subjects")
    return Y, keep, dropped


def _between_groups(df, between: tuple, subj_codes, subjects: list, keep):
    """The between factors' levels, their cells and each kept subject's cell."""
    n = len(subjects)
    # Between factors: constant within each subject.
    group_vals = []
    levels_found: list[tuple] = []
    for f in between:
        per = df.groupby(subj_codes)[f].nunique()
        varying = per.index[per > 1]
        if len(varying):
            raise DesignError(
                f"between factor '{f}' changes within subject(s) "
                f"{[subjects[i] for i in varying[:10]]}"
            )
        first = df.groupby(subj_codes)[f].first().reindex(range(n))
        group_vals.append(first.to_numpy()[keep])
        levels_found.append(_levels(pd.Series(first.to_numpy()[keep], dtype=df[f].dtype)))
    between_levels = tuple(levels_found)
    for f, lv in zip(between, between_levels, strict=True):
        if len(lv) < 2:
            raise DesignError(f"between factor '{f}' needs at least 2 levels, has {list(lv)}")
    between_cells = tuple(itertools.product(*between_levels)) if between else ((),)
    if between:
        bcodes = [
            pd.Categorical(v, categories=list(lv)).codes
            for v, lv in zip(group_vals, between_levels, strict=True)
        ]
        group = np.ravel_multi_index(bcodes, [len(lv) for lv in between_levels])
    else:
        group = np.zeros(len(keep), dtype=np.int64)
    sizes = np.bincount(group, minlength=len(between_cells))
    if (sizes == 0).any():
        empty = [between_cells[g] for g in np.flatnonzero(sizes == 0)]
        raise DesignError(f"between cell(s) {empty} of {list(between)} have no subjects")
    return between_levels, between_cells, group
