"""Repeated-measures and mixed ANOVA with sphericity tests and corrections.

The univariate tests are computed the way car::Anova and afex do it (the multivariate linear
model with orthonormal within-subject contrasts), so any number of within and between factors
costs a few small matrix products, whatever the number of subjects.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np
import pandas as pd

from analysis._anova_algebra import (
    between_terms,
    cell_coding,
    epsilons,
    f_sf,
    group_means,
    hypothesis_ssp,
    mauchly,
    within_transform,
)
from analysis._design import Design, DesignError, as_factor_list, build_design

__all__ = [
    "rm_anova",
    "anova_from_design",
    "anova_batch",
    "subject_error",
    "ANOVA_COLUMNS",
    "CORRECTIONS",
]

CORRECTIONS = ("auto", "gg", "hf", "none")

ANOVA_COLUMNS = [
    "effect",
    "kind",
    "SS",
    "df1",
    "df2",
    "MS",
    "F",
    "p",
    "np2",
    "ges",
    "n2",
    "SS_error",
    "MS_error",
    "sphericity",
    "mauchly_W",
    "mauchly_chi2",
    "mauchly_df",
    "mauchly_p",
    "eps_gg",
    "eps_hf",
    "eps_lb",
    "df1_gg",
    "df2_gg",
    "p_gg",
    "df1_hf",
    "df2_hf",
    "p_hf",
    "correction",
    "df1_corrected",
    "df2_corrected",
    "p_corrected",
]


def anova_from_design(
    design: Design,
    correction: str = "auto",
    ss_type: int = 3,
    observed: Sequence[str] = (),
    alpha_sphericity: float = 0.05,
    include_intercept: bool = False,
) -> pd.DataFrame:
    """The ANOVA table for a built :class:`~analysis._design.Design` (see :func:`rm_anova`).

    ``include_intercept`` adds the grand-mean test as a first row "(Intercept)" (car prints
    it); it never enters η² or generalized η².
    """
    if correction not in CORRECTIONS:
        raise ValueError(f"correction must be one of {CORRECTIONS}, got {correction!r}")
    if ss_type not in (2, 3):
        raise ValueError(f"ss_type must be 2 or 3, got {ss_type!r}")
    observed = as_factor_list(observed)
    unknown = [f for f in observed if f not in design.within + design.between]
    if unknown:
        raise ValueError(f"observed factor(s) {unknown} are not in the design")
    rows, error_ss_total = _effect_rows(design, design.Y[None], ss_type, include_intercept)
    return _anova_table(rows, error_ss_total, observed, correction, alpha_sphericity)


def anova_batch(
    design: Design,
    Y: np.ndarray,
    correction: str = "auto",
    ss_type: int = 3,
    alpha_sphericity: float = 0.05,
) -> dict[str, np.ndarray]:
    """The corrected p of every effect for S data sets of one design at once.

    ``Y`` is S × subjects × within cells, each data set laid out as ``design.Y`` (the same
    subjects' groups and the same cells). The numbers are those of
    :func:`anova_from_design` on each data set (tested), at the cost of a few batched
    matrix products: what ``emostudy power`` runs on hundreds of simulated studies.
    Returns ``{effect: p_corrected (S)}``.
    """
    if correction not in CORRECTIONS:
        raise ValueError(f"correction must be one of {CORRECTIONS}, got {correction!r}")
    Y = np.asarray(Y, dtype=float)
    if Y.ndim != 3 or Y.shape[1:] != design.Y.shape:
        raise ValueError(f"Y must be S × {design.Y.shape[0]} × {design.Y.shape[1]}, got {Y.shape}")
    rows, _ = _effect_rows(design, Y, ss_type, include_intercept=False)
    tests = _tests(_columns(rows), correction, alpha_sphericity)
    return {r["effect"]: tests["p_corrected"][i] for i, r in enumerate(rows)}


def _between_hypotheses(design: Design, Y: np.ndarray, ss_type: int):
    """For S data sets (S × n × k) of the design: the error SSP matrices E (S × k × k,
    within the between-subject groups), one hypothesis SSP per between-subject term (type II
    or III), the terms, the between factors' level counts and the error df."""
    group, sizes = design.group, design.group_sizes
    _, n, k = Y.shape
    n_groups = design.n_groups
    df_e = n - n_groups
    if df_e < 1:
        raise DesignError(f"no error degrees of freedom: {n} subjects in {n_groups} groups")

    means = group_means(Y, group, sizes)
    resid = Y - means[:, group]
    E = np.einsum("snk,snl->skl", resid, resid)

    b_levels = [len(lv) for lv in design.between_levels]
    terms = between_terms(len(design.between))
    C, slices = cell_coding(b_levels, terms)
    Cinv = np.linalg.inv(C)  # rows of Cinv give each coefficient as a contrast of cell means

    def hyp(term_ids: list[int]) -> np.ndarray:
        if not term_ids:
            return np.zeros((len(Y), k, k))
        rows = np.concatenate([np.arange(C.shape[1])[slices[t]] for t in term_ids])
        return hypothesis_ssp(Cinv[rows], means, sizes)

    H = []
    for t, term in enumerate(terms):
        if ss_type == 3:
            H.append(hyp([t]))
        else:
            relatives = [u for u, other in enumerate(terms) if u != t and set(term) < set(other)]
            H.append(hyp(relatives + [t]) - hyp(relatives))
    return E, H, terms, b_levels, df_e


def _effect_rows(
    design: Design, Y: np.ndarray, ss_type: int, include_intercept: bool
) -> tuple[list[dict], np.ndarray]:
    """One row per effect (between term × within stratum): SS, df, the stratum's error SS
    and its sphericity statistics, each an array over the S data sets in ``Y``; and the
    total error SS."""
    E, H, terms, b_levels, df_e = _between_hypotheses(design, Y, ss_type)
    k = E.shape[-1]
    w_levels = tuple(len(lv) for lv in design.within_levels)
    strata = [()] + [
        s
        for r in range(1, len(w_levels) + 1)
        for s in itertools.combinations(range(len(w_levels)), r)
    ]
    rows = []
    error_ss_total = np.zeros(len(Y))
    nan = np.full(len(Y), np.nan)
    for stratum in strata:
        M = within_transform(w_levels, stratum) if w_levels else np.ones((1, 1))
        d = M.shape[1]
        e_s = M.T @ E @ M
        ss_err = np.trace(e_s, axis1=-2, axis2=-1)
        error_ss_total = error_ss_total + ss_err
        sph = {}
        if d > 1:
            cov = e_s / df_e
            gg, hf = epsilons(cov, df_e)
            if d <= df_e:
                w, chi2, mdf, mp = mauchly(cov, df_e, k)
            else:
                w = chi2 = mp = nan
                mdf = d * (d + 1) // 2 - 1
            sph = dict(gg=gg, hf=hf, lb=np.full(len(Y), 1 / d), W=w, chi2=chi2, mdf=mdf, mp=mp)
        for t, term in enumerate(terms):
            if not stratum and not term and not include_intercept:
                continue  # the grand mean is not an effect of interest
            names = [design.between[f] for f in term] + [design.within[f] for f in stratum]
            names = names or ["(Intercept)"]
            df_t = int(np.prod([b_levels[f] - 1 for f in term])) if term else 1
            ss = np.trace(M.T @ H[t] @ M, axis1=-2, axis2=-1)
            rows.append(
                dict(
                    effect=":".join(names),
                    between_idx=term,
                    within_idx=stratum,
                    SS=ss,
                    df1=df_t * d,
                    df2=df_e * d,
                    SS_error=ss_err,
                    d=d,
                    **sph,
                )
            )
    return rows, error_ss_total


def _columns(rows: list[dict]) -> dict[str, np.ndarray]:
    """The rows' statistics as effects × S arrays (NaN where a row has none)."""
    S = len(rows[0]["SS"])
    col = {}
    for key in ("SS", "df1", "df2", "SS_error", "d", "gg", "hf", "lb", "W", "chi2", "mdf", "mp"):
        col[key] = np.array(
            [np.broadcast_to(np.asarray(r.get(key, np.nan), dtype=float), S) for r in rows]
        )
    return col


def _tests(col: dict[str, np.ndarray], correction: str, alpha_sphericity: float) -> dict:
    """F, p, Mauchly's verdict, the GG/HF corrections and the applied one, for the effects
    × S arrays of :func:`_columns`."""
    ss, df1, df2, ss_err, d = col["SS"], col["df1"], col["df2"], col["SS_error"], col["d"]
    ms, ms_err = ss / df1, ss_err / df2
    with np.errstate(divide="ignore", invalid="ignore"):
        F = ms / ms_err
        np2 = ss / (ss + ss_err)
    p = f_sf(F, df1, df2)
    multi = d > 1
    testable = multi & ~np.isnan(col["mp"])
    sphericity = np.select(
        [~multi, ~testable, col["mp"] < alpha_sphericity], ["1 df", "untestable", "violated"], "met"
    )
    eps_hf_capped = np.minimum(np.nan_to_num(col["hf"], nan=1.0), 1.0)
    corr = {}
    for tag, eps in (("gg", col["gg"]), ("hf", eps_hf_capped)):
        e = np.where(multi, eps, np.nan)
        corr[f"df1_{tag}"], corr[f"df2_{tag}"] = df1 * e, df2 * e
        corr[f"p_{tag}"] = f_sf(F, df1 * e, df2 * e)
    if correction == "auto":
        applied = np.where(np.isin(sphericity, ["violated", "untestable"]), "gg", "none")
    else:
        applied = np.where(multi, correction, "none")
    df1_c, df2_c, p_c = df1.copy(), df2.copy(), p.copy()
    for tag in ("gg", "hf"):
        sel = applied == tag
        df1_c[sel] = corr[f"df1_{tag}"][sel]
        df2_c[sel] = corr[f"df2_{tag}"][sel]
        p_c[sel] = corr[f"p_{tag}"][sel]
    return {
        "MS": ms,
        "MS_error": ms_err,
        "F": F,
        "p": p,
        "np2": np2,
        "sphericity": sphericity,
        **corr,
        "correction": applied,
        "df1_corrected": df1_c,
        "df2_corrected": df2_c,
        "p_corrected": p_c,
    }


def _anova_table(
    rows: list[dict],
    error_ss: np.ndarray,
    observed: Sequence[str],
    correction: str,
    alpha_sphericity: float,
) -> pd.DataFrame:
    """F, p, effect sizes, Mauchly's verdict and the corrections, in ANOVA_COLUMNS order,
    for the one data set of ``rows``."""
    # Assemble columns as arrays (one DataFrame at the end: pandas per-column work dominated).
    col = {k: v[:, 0] for k, v in _columns(rows).items()}
    tests = {k: v[:, 0] for k, v in _tests(_columns(rows), correction, alpha_sphericity).items()}
    error_ss_total = float(error_ss[0])
    effect = np.array([r["effect"] for r in rows], dtype=object)
    is_icpt = effect == "(Intercept)"
    kind = np.where(
        is_icpt,
        "intercept",
        np.where([len(r["within_idx"]) > 0 for r in rows], "within", "between"),
    )
    ss, df1, df2, ss_err = col["SS"], col["df1"], col["df2"], col["SS_error"]
    # Generalized eta squared (Olejnik & Algina 2003, as ez/afex): all error SS in the
    # denominator, plus the SS of effects that involve an observed (measured) factor.
    involves_obs = np.array([any(f in e.split(":") for f in observed) for e in effect])
    obs_ss = float(ss[involves_obs].sum())
    ges = ss / (ss + error_ss_total + obs_ss - np.where(involves_obs, ss, 0.0))
    # Eta squared: share of the total (corrected) sum of squares, as pingouin/JAMOVI.
    n2 = ss / (ss[~is_icpt].sum() + error_ss_total)
    ges[is_icpt] = n2[is_icpt] = np.nan
    corr = {k: tests[k] for k in ("df1_gg", "df2_gg", "p_gg", "df1_hf", "df2_hf", "p_hf")}
    out = pd.DataFrame(
        {
            "effect": effect,
            "kind": kind,
            "SS": ss,
            "df1": df1.astype(int),
            "df2": df2.astype(int),
            "MS": tests["MS"],
            "F": tests["F"],
            "p": tests["p"],
            "np2": tests["np2"],
            "ges": ges,
            "n2": n2,
            "SS_error": ss_err,
            "MS_error": tests["MS_error"],
            "sphericity": tests["sphericity"],
            "mauchly_W": col["W"],
            "mauchly_chi2": col["chi2"],
            "mauchly_df": pd.array(
                [None if np.isnan(v) else int(v) for v in col["mdf"]], dtype="Int64"
            ),
            "mauchly_p": col["mp"],
            "eps_gg": col["gg"],
            "eps_hf": col["hf"],
            "eps_lb": col["lb"],
            **corr,
            "correction": tests["correction"],
            "df1_corrected": tests["df1_corrected"],
            "df2_corrected": tests["df2_corrected"],
            "p_corrected": tests["p_corrected"],
        }
    )
    return out  # built in ANOVA_COLUMNS order (tests check it)


def subject_error(design: Design) -> dict:
    """The between-subjects error stratum (JASP's "Residuals" row): SS, df, MS."""
    Y, group, sizes = design.Y, design.group, design.group_sizes
    subject_mean = Y.mean(axis=1)
    group_mean = np.bincount(group, weights=subject_mean) / sizes
    ss = float(Y.shape[1] * np.sum((subject_mean - group_mean[group]) ** 2))
    df = design.n_subjects - design.n_groups
    return {"SS": ss, "df": df, "MS": ss / df}


def rm_anova(
    data: pd.DataFrame,
    dv: str,
    subject: str,
    within: str | Sequence[str] = (),
    between: str | Sequence[str] = (),
    correction: str = "auto",
    ss_type: int = 3,
    observed: Sequence[str] = (),
    drop_incomplete: bool = False,
) -> pd.DataFrame:
    """Repeated-measures / mixed ANOVA with Mauchly's test and GG, HF and lower-bound ε.

    Parameters
    ----------
    data : long-format DataFrame, one row per subject × within cell.
    dv, subject : column names of the dependent variable and the subject identifier.
    within, between : factor column names; any number of each (at least one in all).
    correction : which corrected df/p go to ``p_corrected``: ``"auto"`` (GG where Mauchly's
        p < .05 or the test is not possible, as Pan et al. 2023 and rstatix), ``"gg"``,
        ``"hf"`` or ``"none"``.
    ss_type : 3 (SPSS/afex default, effect-coded) or 2 (car's default); they differ only
        with unequal between-group sizes.
    observed : factors that were measured, not manipulated, for generalized η².
    drop_incomplete : remove subjects with a missing cell instead of raising.

    Returns
    -------
    DataFrame, one row per effect (between effects first, then each within stratum), columns
    ``ANOVA_COLUMNS``: SS, df1, df2, MS, F, p; ``np2`` partial η²; ``ges`` generalized η²;
    ``SS_error``/``MS_error`` of the effect's error stratum; ``sphericity`` one of
    "1 df", "met", "violated" or "untestable" (the effect's dimension d exceeds the error df,
    so Mauchly's test is undefined and its W/χ²/p are NaN); ``eps_gg``, ``eps_hf`` (printed
    uncapped like ez/car; capped at 1 for ``p_hf``), ``eps_lb``; the GG/HF df and p; the
    ``correction`` applied and ``df1_corrected``, ``df2_corrected``, ``p_corrected``;
    ``n2`` η² (share of the total SS).

    Notes
    -----
    Mauchly's χ² p-value follows R's ``mauchly.test`` exactly (its second-order term uses
    the total number of within cells). HF ε is the Lecoutre-corrected formula of car, afex
    and ez: ((df_e+1)·d·ε_GG − 2) / (d·(df_e − d·ε_GG)).

    Examples
    --------
    >>> import pandas as pd
    >>> from analysis import rm_anova
    >>> df = pd.DataFrame({"s": [1, 1, 1, 2, 2, 2, 3, 3, 3, 4, 4, 4],
    ...                    "t": ["a", "b", "c"] * 4,
    ...                    "y": [1, 3, 4, 2, 3, 6, 1, 4, 4, 2, 5, 7]})
    >>> aov = rm_anova(df, dv="y", subject="s", within="t")
    >>> aov[["effect", "df1", "df2", "F"]].round(3)     # pingouin.rm_anova: F 24.428571
      effect  df1  df2       F
    0      t    2    6  24.429
    """
    design = build_design(
        data,
        dv=dv,
        subject=subject,
        within=within,
        between=between,
        drop_incomplete=drop_incomplete,
    )
    return anova_from_design(design, correction=correction, ss_type=ss_type, observed=observed)
