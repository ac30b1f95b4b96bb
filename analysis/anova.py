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
from scipy import stats

from analysis._design import Design, DesignError, as_factor_list, build_design

__all__ = ["rm_anova", "anova_from_design", "subject_error", "ANOVA_COLUMNS", "CORRECTIONS"]

CORRECTIONS = ("auto", "gg", "hf", "none")

ANOVA_COLUMNS = [
    "effect", "kind", "SS", "df1", "df2", "MS", "F", "p", "np2", "ges", "n2", "SS_error",
    "MS_error",
    "sphericity", "mauchly_W", "mauchly_chi2", "mauchly_df", "mauchly_p",
    "eps_gg", "eps_hf", "eps_lb", "df1_gg", "df2_gg", "p_gg", "df1_hf", "df2_hf", "p_hf",
    "correction", "df1_corrected", "df2_corrected", "p_corrected",
]


def _orthonormal_contrasts(levels: int) -> np.ndarray:
    """An orthonormal basis (levels × levels-1) of the contrasts orthogonal to the mean."""
    helmert = np.zeros((levels, levels - 1))
    for j in range(1, levels):
        helmert[:j, j - 1] = 1.0
        helmert[j, j - 1] = -j
    return helmert / np.linalg.norm(helmert, axis=0)


def _within_transform(levels: Sequence[int], subset: tuple[int, ...]) -> np.ndarray:
    """Kronecker product: contrasts for factors in ``subset``, the normalised mean otherwise."""
    m = np.ones((1, 1))
    for i, n in enumerate(levels):
        part = _orthonormal_contrasts(n) if i in subset else np.full((n, 1), 1 / np.sqrt(n))
        m = np.kron(m, part)
    return m


def _sum_coding(levels: int) -> np.ndarray:
    """R's contr.sum: levels × (levels-1), last level -1."""
    return np.vstack([np.eye(levels - 1), -np.ones((1, levels - 1))])


def _between_terms(n_between: int) -> list[tuple[int, ...]]:
    terms: list[tuple[int, ...]] = [()]
    for r in range(1, n_between + 1):
        terms.extend(itertools.combinations(range(n_between), r))
    return terms


def _cell_coding(levels: Sequence[int], terms: list[tuple[int, ...]]) -> tuple[np.ndarray, list]:
    """Rows: between cells (C order); columns: effect-coded terms. Returns (C, column slices)."""
    cells = list(itertools.product(*[range(n) for n in levels])) if levels else [()]
    blocks, slices, start = [], [], 0
    for term in terms:
        cols = []
        for cell in cells:
            row = np.ones(1)
            for f in term:
                row = np.kron(row, _sum_coding(levels[f])[cell[f]])
            cols.append(row)
        block = np.array(cols)
        blocks.append(block)
        slices.append(slice(start, start + block.shape[1]))
        start += block.shape[1]
    return np.hstack(blocks), slices


def _hypothesis_ssp(A: np.ndarray, means: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """SSP of the hypothesis A·(cell means) = 0 in the cell-means model (K × K)."""
    am = A @ means
    middle = (A / sizes) @ A.T
    return am.T @ np.linalg.solve(middle, am)


def _mauchly(cov: np.ndarray, df_e: int, n_cells: int) -> tuple[float, float, int, float]:
    """Mauchly's W, χ², df and p as R's mauchly.test (w2 with the total cell count)."""
    d = cov.shape[0]
    eig = np.linalg.eigvalsh(cov)
    if eig.min() <= eig.max() * 1e-12:
        return (np.nan,) * 4  # singular: W would be 0 and p meaningless
    log_w = np.sum(np.log(eig)) - d * np.log(eig.sum() / d)
    rho = 1 - (2 * d**2 + d + 2) / (6 * d * df_e)
    # R uses the number of within cells (not d) in one place of w2; matched on purpose.
    w2 = ((d + 2) * (d - 1) * (d - 2) * (2 * d**3 + 6 * d**2 + 3 * n_cells + 2)
          / (288 * (df_e * d * rho) ** 2))
    z = -df_e * rho * log_w
    f = d * (d + 1) // 2 - 1
    p1 = stats.chi2.sf(z, f)
    p2 = stats.chi2.sf(z, f + 4)
    return float(np.exp(log_w)), float(z), int(f), float(min(max(p1 + w2 * (p2 - p1), 0.0), 1.0))


def _epsilons(cov: np.ndarray, df_e: int) -> tuple[float, float]:
    d = cov.shape[0]
    gg = np.trace(cov) ** 2 / (d * np.trace(cov @ cov))
    denom = d * (df_e - d * gg)
    # car/afex/ez (Lecoutre-corrected) Huynh-Feldt; undefined where the denominator is ≤ 0.
    hf = ((df_e + 1) * d * gg - 2) / denom if denom > 0 else np.nan
    return float(gg), float(hf)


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

    Y, group, sizes = design.Y, design.group, design.group_sizes
    n, k = Y.shape
    n_groups = design.n_groups
    df_e = n - n_groups
    if df_e < 1:
        raise DesignError(f"no error degrees of freedom: {n} subjects in {n_groups} groups")

    means = np.zeros((n_groups, k))
    np.add.at(means, group, Y)
    means /= sizes[:, None]
    resid = Y - means[group]
    E = resid.T @ resid

    b_levels = [len(lv) for lv in design.between_levels]
    terms = _between_terms(len(design.between))
    C, slices = _cell_coding(b_levels, terms)
    Cinv = np.linalg.inv(C)  # rows of Cinv give each coefficient as a contrast of cell means

    def hyp(term_ids: list[int]) -> np.ndarray:
        if not term_ids:
            return np.zeros((k, k))
        rows = np.concatenate([np.arange(k_)[slices[t]] for t in term_ids
                               for k_ in [C.shape[1]]])
        return _hypothesis_ssp(Cinv[rows], means, sizes)

    H = []
    for t, term in enumerate(terms):
        if ss_type == 3:
            H.append(hyp([t]))
        else:
            relatives = [u for u, other in enumerate(terms)
                         if u != t and set(term) < set(other)]
            H.append(hyp(relatives + [t]) - hyp(relatives))

    w_levels = [len(lv) for lv in design.within_levels]
    strata = [()] + [s for r in range(1, len(w_levels) + 1)
                     for s in itertools.combinations(range(len(w_levels)), r)]
    rows = []
    error_ss_total = 0.0
    for stratum in strata:
        M = _within_transform(w_levels, stratum) if w_levels else np.ones((1, 1))
        d = M.shape[1]
        e_s = M.T @ E @ M
        ss_err = float(np.trace(e_s))
        error_ss_total += ss_err
        sph = {}
        if d > 1:
            cov = e_s / df_e
            gg, hf = _epsilons(cov, df_e)
            if d <= df_e:
                w, chi2, mdf, mp = _mauchly(cov, df_e, k)
            else:
                w = chi2 = mp = np.nan
                mdf = d * (d + 1) // 2 - 1
            sph = dict(gg=gg, hf=hf, lb=1 / d, W=w, chi2=chi2, mdf=mdf, mp=mp)
        for t, term in enumerate(terms):
            if not stratum and not term and not include_intercept:
                continue  # the grand mean is not an effect of interest
            names = [design.between[f] for f in term] + [design.within[f] for f in stratum]
            names = names or ["(Intercept)"]
            df_t = int(np.prod([b_levels[f] - 1 for f in term])) if term else 1
            ss = float(np.trace(M.T @ H[t] @ M))
            rows.append(dict(effect=":".join(names), between_idx=term, within_idx=stratum,
                             SS=ss, df1=df_t * d, df2=df_e * d, SS_error=ss_err, d=d, **sph))

    out = pd.DataFrame(rows)
    out["kind"] = np.where(out["within_idx"].map(len) > 0, "within", "between")
    out.loc[out["effect"] == "(Intercept)", "kind"] = "intercept"
    out["MS"] = out["SS"] / out["df1"]
    out["MS_error"] = out["SS_error"] / out["df2"]
    with np.errstate(divide="ignore", invalid="ignore"):
        out["F"] = out["MS"] / out["MS_error"]
        out["np2"] = out["SS"] / (out["SS"] + out["SS_error"])
    out["p"] = stats.f.sf(out["F"], out["df1"], out["df2"])

    # Generalized eta squared (Olejnik & Algina 2003, as ez/afex): all error SS in the
    # denominator, plus the SS of effects that involve an observed (measured) factor.
    effects = out["effect"] != "(Intercept)"
    involves_observed = out["effect"].map(lambda e: any(f in e.split(":") for f in observed))
    obs_ss = float(out.loc[involves_observed, "SS"].sum())
    out["ges"] = out["SS"] / (out["SS"] + error_ss_total + obs_ss
                              - np.where(involves_observed, out["SS"], 0.0))
    # Eta squared: share of the total (corrected) sum of squares, as pingouin/JAMOVI.
    out["n2"] = out["SS"] / (out.loc[effects, "SS"].sum() + error_ss_total)
    out.loc[~effects, ["ges", "n2"]] = np.nan

    for col in ("gg", "hf", "lb", "W", "chi2", "mdf", "mp"):
        if col not in out:
            out[col] = np.nan
    out = out.rename(columns={"gg": "eps_gg", "hf": "eps_hf", "lb": "eps_lb", "W": "mauchly_W",
                              "chi2": "mauchly_chi2", "mdf": "mauchly_df", "mp": "mauchly_p"})
    multi = out["d"] > 1
    testable = multi & out["mauchly_p"].notna()
    out["sphericity"] = np.select(
        [~multi, ~testable, out["mauchly_p"] < alpha_sphericity],
        ["1 df", "untestable", "violated"], "met")
    eps_hf_capped = np.minimum(out["eps_hf"].fillna(1.0), 1.0)
    for tag, eps in (("gg", out["eps_gg"]), ("hf", eps_hf_capped)):
        out[f"df1_{tag}"] = np.where(multi, out["df1"] * eps, np.nan)
        out[f"df2_{tag}"] = np.where(multi, out["df2"] * eps, np.nan)
        out[f"p_{tag}"] = np.where(multi, stats.f.sf(out["F"], out[f"df1_{tag}"],
                                                     out[f"df2_{tag}"]), np.nan)

    if correction == "auto":
        applied = np.where(out["sphericity"].isin(["violated", "untestable"]), "gg", "none")
    else:
        applied = np.where(multi, correction, "none")
    out["correction"] = applied
    for col, base in (("df1_corrected", "df1"), ("df2_corrected", "df2"), ("p_corrected", "p")):
        out[col] = out[base].astype(float)
        for tag in ("gg", "hf"):
            sel = out["correction"] == tag
            out.loc[sel, col] = out.loc[sel, f"{base}_{tag}"]
    out["mauchly_df"] = out["mauchly_df"].astype("Int64")
    return out[ANOVA_COLUMNS].reset_index(drop=True)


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
    >>> aov[["effect", "df1", "df2", "F"]].round(3)
      effect  df1  df2     F
    0      t    2    6  19.5
    """
    design = build_design(data, dv=dv, subject=subject, within=within, between=between,
                          drop_incomplete=drop_incomplete)
    return anova_from_design(design, correction=correction, ss_type=ss_type, observed=observed)
