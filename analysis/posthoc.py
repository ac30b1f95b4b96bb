"""Pairwise comparisons of estimated marginal means (SPSS EMMEANS semantics).

Every comparison is one linear contrast Λ (between cells × within cells) on the cell-means
model: estimate Σ Λ∘M, variance Σ_g λ_g' Σ̂ λ_g / n_g with Σ̂ the pooled within-group
covariance, df = N − groups. With one group this is the paired t-test on participants'
marginal means (what JASP and SPSS print for a repeated-measures post hoc).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np
import pandas as pd
from scipy import special

from analysis._design import Design, as_factor_list, build_design

__all__ = [
    "pairwise_tests",
    "pairwise_from_design",
    "pairwise_batch",
    "adjust_pvalues",
    "POSTHOC_COLUMNS",
]

ADJUSTMENTS = ("bonferroni", "holm", "none")

POSTHOC_COLUMNS = [
    "effect",
    "by",
    "A",
    "B",
    "mean_A",
    "mean_B",
    "mean_diff",
    "SE",
    "t",
    "df",
    "p_unc",
    "p_bonferroni",
    "p_holm",
    "adjust",
    "p_adj",
    "ci_low",
    "ci_high",
    "cohen_d",
]


def adjust_pvalues(p: Sequence[float], method: str) -> np.ndarray:
    """Bonferroni, Holm (step-down) or no adjustment, as R's p.adjust."""
    pv = np.asarray(p, dtype=float)
    m = len(pv)
    if method == "none" or m == 0:
        return pv.copy()
    if method == "bonferroni":
        return np.minimum(pv * m, 1.0)
    if method == "holm":
        order = np.argsort(pv, kind="stable")
        stepped = np.maximum.accumulate((m - np.arange(m)) * pv[order])
        out = np.empty(m)
        out[order] = np.minimum(stepped, 1.0)
        return out
    raise ValueError(f"padjust must be one of {ADJUSTMENTS}, got {method!r}")


def _cell_codes(levels: tuple[tuple, ...]) -> list[np.ndarray]:
    """Per factor, the level index of every cell (C order), for vectorised matching."""
    shape = [len(lv) for lv in levels]
    return list(np.unravel_index(np.arange(int(np.prod(shape))), shape)) if shape else []


def _weights(design: Design, codes: dict, fixed: dict) -> np.ndarray:
    """Λ for the unweighted marginal mean over all cells that match ``fixed`` levels."""
    w = np.ones(codes["within_n"])
    for f, lv, cc in zip(design.within, design.within_levels, codes["within"], strict=True):
        if f in fixed:
            w = w * (cc == lv.index(fixed[f]))
    c = np.ones(design.n_groups)
    for f, lv, cc in zip(design.between, design.between_levels, codes["between"], strict=True):
        if f in fixed:
            c = c * (cc == lv.index(fixed[f]))
    return np.outer(c / c.sum(), w / w.sum())


def _label(levels: tuple) -> str:
    return ", ".join(str(v) for v in levels)


def pairwise_from_design(
    design: Design,
    effect: str | Sequence[str],
    by: str | Sequence[str] | None = None,
    padjust: str = "bonferroni",
    alpha: float = 0.05,
) -> pd.DataFrame:
    """Pairwise comparisons for a built design (see :func:`pairwise_tests`)."""
    effect = as_factor_list(effect)
    by = as_factor_list(by)
    if padjust not in ADJUSTMENTS:
        raise ValueError(f"padjust must be one of {ADJUSTMENTS}, got {padjust!r}")
    factors = design.within + design.between
    levels = dict(zip(design.within, design.within_levels, strict=True))
    levels.update(zip(design.between, design.between_levels, strict=True))
    for f in (*effect, *by):
        if f not in factors:
            raise ValueError(f"factor '{f}' is not in the design {list(factors)}")
    if set(effect) & set(by):
        raise ValueError("a factor cannot be both compared and conditioned on")

    df = design.n_subjects - design.n_groups
    cols: dict[str, list] = {c: [] for c in POSTHOC_COLUMNS}
    for by_levels, pairs, res in _comparisons(design, design.Y[None], effect, by, levels):
        est, se, t, p_unc = (res[k][0] for k in ("est", "se", "t", "p_unc"))
        mean_a, mean_b = res["mean_a"][0], res["mean_b"][0]
        # Simultaneous Bonferroni intervals (SPSS); Holm has no interval of its own.
        m = len(pairs) if padjust != "none" else 1
        crit = special.stdtrit(df, 1 - alpha / (2 * m))
        cols["effect"] += [":".join(effect)] * len(pairs)
        cols["by"] += [_label(by_levels) if by else ""] * len(pairs)
        cols["A"] += [_label(a) for a, _ in pairs]
        cols["B"] += [_label(b) for _, b in pairs]
        for name, values in (
            ("mean_A", mean_a),
            ("mean_B", mean_b),
            ("mean_diff", est),
            ("SE", se),
            ("t", t),
            ("p_unc", p_unc),
            ("p_bonferroni", adjust_pvalues(p_unc, "bonferroni")),
            ("p_holm", adjust_pvalues(p_unc, "holm")),
            ("p_adj", adjust_pvalues(p_unc, padjust)),
            ("ci_low", est - crit * se),
            ("ci_high", est + crit * se),
            ("cohen_d", est / res["sd_cells"][0]),
        ):
            cols[name] += values.tolist()
        cols["df"] += [float(df)] * len(pairs)
        cols["adjust"] += [padjust] * len(pairs)
    return pd.DataFrame(cols)  # cols is keyed in POSTHOC_COLUMNS order


def _comparisons(design: Design, Y: np.ndarray, effect: tuple, by: tuple, levels: dict):
    """For S data sets (S × n × k) of the design, per ``by`` level: (the level, the pairs of
    ``effect`` levels, {"mean_a", "mean_b", "est", "se", "t", "p_unc", "sd_cells"}: arrays
    of S × pairs, and S for ``sd_cells``)."""
    group, sizes = design.group, design.group_sizes
    onehot = (group[None, :] == np.arange(design.n_groups)[:, None]).astype(float)
    means = np.einsum("gn,snk->sgk", onehot, Y) / sizes[:, None]
    resid = Y - means[:, group]
    df = design.n_subjects - design.n_groups
    sigma = np.einsum("snk,snl->skl", resid, resid) / df
    sd_cells = np.sqrt(np.mean(np.diagonal(sigma, axis1=1, axis2=2), axis=1))  # JASP's d
    codes = {
        "within": _cell_codes(design.within_levels),
        "within_n": Y.shape[2],
        "between": _cell_codes(design.between_levels),
    }
    inv_n = 1 / sizes
    for by_levels in itertools.product(*[levels[f] for f in by]):
        fixed_by = dict(zip(by, by_levels, strict=True))
        pairs = list(itertools.combinations(itertools.product(*[levels[f] for f in effect]), 2))
        lam_a = np.array(
            [
                _weights(design, codes, {**fixed_by, **dict(zip(effect, a, strict=True))})
                for a, _ in pairs
            ]
        )
        lam_b = np.array(
            [
                _weights(design, codes, {**fixed_by, **dict(zip(effect, b, strict=True))})
                for _, b in pairs
            ]
        )
        lam = lam_a - lam_b
        mean_a = np.einsum("pgk,sgk->sp", lam_a, means)
        mean_b = np.einsum("pgk,sgk->sp", lam_b, means)
        est = mean_a - mean_b
        # A variance is ≥ 0; rounding can give -1e-17 when sigma is rank-deficient (small n).
        se = np.sqrt(np.maximum(np.einsum("pgk,skl,pgl,g->sp", lam, sigma, lam, inv_n), 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            t = est / se
        p_unc = 2 * special.stdtr(df, -np.abs(t))
        yield (
            by_levels,
            pairs,
            {
                "mean_a": mean_a,
                "mean_b": mean_b,
                "est": est,
                "se": se,
                "t": t,
                "p_unc": p_unc,
                "sd_cells": sd_cells,
            },
        )


def pairwise_batch(
    design: Design, Y: np.ndarray, effect: str | Sequence[str], padjust: str = "bonferroni"
) -> dict[str, np.ndarray]:
    """The adjusted p of every pair of ``effect`` levels for S data sets of one design
    (S × subjects × cells, laid out as ``design.Y``), as :func:`pairwise_from_design`
    gives them one data set at a time. Returns ``{"A vs B": p_adj (S)}``."""
    effect = as_factor_list(effect)
    if padjust not in ADJUSTMENTS:
        raise ValueError(f"padjust must be one of {ADJUSTMENTS}, got {padjust!r}")
    levels = dict(zip(design.within, design.within_levels, strict=True))
    levels.update(zip(design.between, design.between_levels, strict=True))
    out = {}
    for _, pairs, res in _comparisons(design, np.asarray(Y, dtype=float), effect, (), levels):
        p_adj = np.stack([adjust_pvalues(row, padjust) for row in res["p_unc"]])
        for j, (a, b) in enumerate(pairs):
            out[f"{_label(a)} vs {_label(b)}"] = p_adj[:, j]
    return out


def pairwise_tests(
    data: pd.DataFrame,
    dv: str,
    subject: str,
    effect: str | Sequence[str],
    within: str | Sequence[str] = (),
    between: str | Sequence[str] = (),
    by: str | Sequence[str] | None = None,
    padjust: str = "bonferroni",
    alpha: float = 0.05,
    drop_incomplete: bool = False,
) -> pd.DataFrame:
    """Pairwise comparisons of marginal means, adjusted for multiple comparisons.

    Parameters
    ----------
    effect : the factor whose levels are compared (a main effect), or several factors whose
        cells are all compared pairwise (e.g. ``("drink", "imagery")``: 36 pairs).
    within, between : the full design; means are marginal over the factors not named in
        ``effect``/``by`` (unweighted over between cells, as SPSS EMMEANS).
    by : compare ``effect`` separately within each level of these factors (simple effects);
        each level is its own family for the adjustment.
    padjust : "bonferroni" (default, as the paper), "holm" or "none".

    Returns
    -------
    DataFrame, one row per pair: ``by`` level, ``A`` and ``B`` (level labels), their marginal
    means, ``mean_diff`` = A − B, ``SE``, ``t``, ``df`` (N − between groups), ``p_unc``,
    ``p_bonferroni``, ``p_holm``, ``p_adj`` (by ``padjust``), the Bonferroni-adjusted
    ``ci_low``/``ci_high`` (unadjusted when ``padjust="none"``), and ``cohen_d`` = mean_diff
    over the root mean of the cell variances (JASP's convention).

    Examples
    --------
    >>> import pandas as pd
    >>> from analysis import pairwise_tests
    >>> df = pd.DataFrame({"s": [1, 1, 1, 2, 2, 2, 3, 3, 3, 4, 4, 4],
    ...                    "t": ["a", "b", "c"] * 4,
    ...                    "y": [1, 3, 4, 2, 3, 6, 1, 4, 4, 2, 5, 7]})
    >>> pairwise_tests(df, "y", "s", effect="t", within="t")[["A", "B", "mean_diff", "p_adj"]]
       A  B  mean_diff     p_adj
    0  a  b      -2.25  0.054660
    1  a  c      -3.75  0.012996
    2  b  c      -1.50  0.308184

    (pingouin.pairwise_tests with ``padjust="bonf"`` gives the same p_corr.)
    """
    design = build_design(
        data,
        dv=dv,
        subject=subject,
        within=within,
        between=between,
        drop_incomplete=drop_incomplete,
    )
    return pairwise_from_design(design, effect=effect, by=by, padjust=padjust, alpha=alpha)
