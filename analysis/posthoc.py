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
from scipy import stats

from analysis._design import Design, as_factor_list, build_design

__all__ = ["pairwise_tests", "pairwise_from_design", "adjust_pvalues", "POSTHOC_COLUMNS"]

ADJUSTMENTS = ("bonferroni", "holm", "none")

POSTHOC_COLUMNS = [
    "effect", "by", "A", "B", "mean_A", "mean_B", "mean_diff", "SE", "t", "df", "p_unc",
    "p_bonferroni", "p_holm", "adjust", "p_adj", "ci_low", "ci_high", "cohen_d",
]


def adjust_pvalues(p: Sequence[float], method: str) -> np.ndarray:
    """Bonferroni, Holm (step-down) or no adjustment, as R's p.adjust."""
    p = np.asarray(p, dtype=float)
    m = len(p)
    if method == "none" or m == 0:
        return p.copy()
    if method == "bonferroni":
        return np.minimum(p * m, 1.0)
    if method == "holm":
        order = np.argsort(p, kind="stable")
        stepped = np.maximum.accumulate((m - np.arange(m)) * p[order])
        out = np.empty(m)
        out[order] = np.minimum(stepped, 1.0)
        return out
    raise ValueError(f"padjust must be one of {ADJUSTMENTS}, got {method!r}")


def _weights(design: Design, fixed: dict) -> np.ndarray:
    """Λ for the unweighted marginal mean over all cells that match ``fixed`` levels."""
    w = np.ones(len(design.within_cells))
    for i, f in enumerate(design.within):
        if f in fixed:
            w *= np.array([cell[i] == fixed[f] for cell in design.within_cells], dtype=float)
    c = np.ones(design.n_groups)
    for i, f in enumerate(design.between):
        if f in fixed:
            c *= np.array([cell[i] == fixed[f] for cell in design.between_cells], dtype=float)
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

    Y, group, sizes = design.Y, design.group, design.group_sizes
    means = np.zeros((design.n_groups, Y.shape[1]))
    np.add.at(means, group, Y)
    means /= sizes[:, None]
    resid = Y - means[group]
    df = design.n_subjects - design.n_groups
    sigma = resid.T @ resid / df
    sd_cells = np.sqrt(np.mean(np.diag(sigma)))  # JASP's Cohen's d denominator

    rows = []
    for by_levels in itertools.product(*[levels[f] for f in by]):
        fixed_by = dict(zip(by, by_levels, strict=True))
        family = []
        for a, b in itertools.combinations(itertools.product(*[levels[f] for f in effect]), 2):
            lam_a = _weights(design, {**fixed_by, **dict(zip(effect, a, strict=True))})
            lam_b = _weights(design, {**fixed_by, **dict(zip(effect, b, strict=True))})
            lam = lam_a - lam_b
            var = float(np.einsum("gk,kl,gl,g->", lam, sigma, lam, 1 / sizes))
            est = float(np.sum(lam * means))
            family.append(dict(
                effect=":".join(effect), by=_label(by_levels) if by else "",
                A=_label(a), B=_label(b), mean_A=float(np.sum(lam_a * means)),
                mean_B=float(np.sum(lam_b * means)), mean_diff=est, SE=np.sqrt(var)))
        fam = pd.DataFrame(family)
        with np.errstate(divide="ignore", invalid="ignore"):
            fam["t"] = fam["mean_diff"] / fam["SE"]
        fam["df"] = float(df)
        fam["p_unc"] = 2 * stats.t.sf(np.abs(fam["t"]), df)
        fam["p_bonferroni"] = adjust_pvalues(fam["p_unc"], "bonferroni")
        fam["p_holm"] = adjust_pvalues(fam["p_unc"], "holm")
        fam["adjust"] = padjust
        fam["p_adj"] = adjust_pvalues(fam["p_unc"], padjust)
        # Simultaneous Bonferroni intervals (SPSS); Holm has no interval of its own.
        m = len(fam) if padjust != "none" else 1
        crit = stats.t.ppf(1 - alpha / (2 * m), df)
        fam["ci_low"] = fam["mean_diff"] - crit * fam["SE"]
        fam["ci_high"] = fam["mean_diff"] + crit * fam["SE"]
        fam["cohen_d"] = fam["mean_diff"] / sd_cells
        rows.append(fam)
    return pd.concat(rows, ignore_index=True)[POSTHOC_COLUMNS]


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
    0  a  b      -2.25  0.023376
    1  a  c      -3.75  0.022140
    2  b  c      -1.50  0.261216
    """
    design = build_design(data, dv=dv, subject=subject, within=within, between=between,
                          drop_incomplete=drop_incomplete)
    return pairwise_from_design(design, effect=effect, by=by, padjust=padjust, alpha=alpha)
