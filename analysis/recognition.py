"""The report's model of recognition: a binomial GLMM of the trials, ``method`` fixed, random
intercepts for participants and stimuli, every pair of levels as a log-odds contrast, and
the comparison of those contrasts with the ANOVA's post hoc.

``recognition_glmm`` fits by the Laplace approximation of ``analysis/glmm.py`` (as glmer);
``method="vb"`` keeps the earlier variational-Bayes fit (statsmodels
``BinomialBayesMixedGLM``), whose intervals are too narrow (docs/analysis.md).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import pandas as pd

from analysis.glmm import glmm_binomial

__all__ = ["GlmmFit", "recognition_glmm", "compare_with_anova"]


@dataclass
class GlmmFit:
    terms: pd.DataFrame  # term, estimate (log-odds), se, z, p, odds_ratio, ci_low, ci_high
    contrasts: pd.DataFrame  # A, B, difference (log-odds B − A), se, ci, p, excludes_zero
    variance: pd.DataFrame  # component, variance, sd
    n_trials: int
    n_participants: int
    n_stimuli: int
    method: str = "laplace"
    se_route: str = "glmer"  # GlmmResult.se_route; "vb" for variational Bayes


def recognition_glmm(
    trials: pd.DataFrame,
    factor: str = "method",
    reference: str | None = None,
    outcome: str = "recognition",
    subject: str = "participant_id",
    item: str = "stimulus_id",
    levels: list[str] | None = None,
    method: str = "laplace",
) -> GlmmFit:
    """Fit ``logit P(outcome) ~ factor`` with random intercepts for ``subject`` and ``item``
    to trial rows (one per response, a 0/1 ``outcome``). ``levels`` orders the factor's
    levels (default: sorted), the reference first. ``method``: ``laplace`` (as glmer) or
    ``vb`` (variational Bayes, statsmodels)."""
    d = trials[[outcome, factor, subject, item]].copy()
    d[outcome] = d[outcome].astype(float)
    present = set(d[factor].astype(str))
    levels = [lv for lv in (levels or sorted(present)) if lv in present]
    reference = reference if reference in levels else levels[0]
    order = [reference, *[lv for lv in levels if lv != reference]]
    d["_level"] = pd.Categorical(d[factor].astype(str), categories=order)
    d["_subject"], d["_item"] = d[subject].astype(str), d[item].astype(str)
    route = "vb"
    if method == "vb":
        mean, cov, variance = _fit_vb(d, outcome)
    elif method == "laplace":
        named = d.assign(
            **{factor: d["_level"].astype(str), subject: d["_subject"], item: d["_item"]}
        )
        res = glmm_binomial(named, outcome, [factor], [subject, item], levels={factor: order})
        mean, cov, route = res.fixed["estimate"].to_numpy(), res.vcov, res.se_route
        variance = pd.DataFrame(
            {
                "component": ["participant", "stimulus"],
                "variance": res.random["variance"].to_numpy(),
                "sd": res.random["sd"].to_numpy(),
            }
        )
    else:
        raise ValueError(f"method must be 'laplace' or 'vb', got {method!r}")
    from scipy import stats

    sd = np.sqrt(np.diag(cov))
    names = ["intercept"] + [f"{lv} vs {reference}" for lv in order[1:]]
    terms = pd.DataFrame(
        {
            "term": names,
            "estimate": mean,
            "se": sd,
            "z": mean / sd,
            "p": 2 * stats.norm.sf(np.abs(mean / sd)),
            "odds_ratio": np.exp(mean),
            "ci_low": mean - 1.96 * sd,
            "ci_high": mean + 1.96 * sd,
        }
    )
    # Every pair of levels, B − A on the log-odds scale, with the coefficients' covariance.
    idx = {lv: k for k, lv in enumerate(order)}  # 0: the reference (intercept only)
    rows = []
    for a, b in itertools.combinations(order, 2):
        c = np.zeros(len(mean))
        if idx[b]:
            c[idx[b]] += 1
        if idx[a]:
            c[idx[a]] -= 1
        diff, s = float(c @ mean), float(np.sqrt(c @ cov @ c))
        rows.append(
            {
                "A": a,
                "B": b,
                "difference": diff,
                "se": s,
                "ci_low": diff - 1.96 * s,
                "ci_high": diff + 1.96 * s,
                "p": float(2 * stats.norm.sf(abs(diff) / s)),
                "excludes_zero": bool(diff - 1.96 * s > 0 or diff + 1.96 * s < 0),
            }
        )
    return GlmmFit(
        terms,
        pd.DataFrame(rows),
        variance,
        len(d),
        d["_subject"].nunique(),
        d["_item"].nunique(),
        method,
        route,
    )


def _fit_vb(d: pd.DataFrame, outcome: str):
    """Variational Bayes (statsmodels): posterior means, a diagonal covariance (mean-field
    treats the coefficients as independent) and the random-intercept SDs."""
    try:
        from statsmodels.genmod.bayes_mixed_glm import BinomialBayesMixedGLM
    except ImportError:
        raise ImportError(
            "method='vb' needs statsmodels: pip install 'emostudy[compare]'"
        ) from None

    model = BinomialBayesMixedGLM.from_formula(
        f"{outcome} ~ C(_level)", {"participant": "0 + C(_subject)", "stimulus": "0 + C(_item)"}, d
    )
    res = model.fit_vb(rng=0)  # its starting SDs are random: seeded, same bytes
    sd = np.exp(np.asarray(res.vcp_mean))
    variance = pd.DataFrame({"component": ["participant", "stimulus"], "variance": sd**2, "sd": sd})
    return np.asarray(res.fe_mean), np.diag(np.asarray(res.fe_sd) ** 2), variance


def compare_with_anova(fit: GlmmFit, posthoc: pd.DataFrame, alpha: float) -> pd.DataFrame:
    """Per pair of levels: the ANOVA's Bonferroni post hoc against the model's contrast
    (its 95 % Wald interval excludes 0, or not)."""
    rows = []
    for c in fit.contrasts.to_dict("records"):
        match = posthoc[
            ((posthoc["A"] == c["A"]) & (posthoc["B"] == c["B"]))
            | ((posthoc["A"] == c["B"]) & (posthoc["B"] == c["A"]))
        ]
        p_adj = float(match["p_adj"].iloc[0]) if len(match) else float("nan")
        anova_sig = bool(p_adj < alpha) if len(match) else None
        rows.append(
            {
                "A": c["A"],
                "B": c["B"],
                "anova_p_adj": p_adj,
                "anova_significant": anova_sig,
                "glmm_log_odds_difference": c["difference"],
                "glmm_ci": f"[{c['ci_low']:.2f}, {c['ci_high']:.2f}]",
                "glmm_p": c["p"],
                "glmm_excludes_zero": c["excludes_zero"],
                "agree": None if anova_sig is None else anova_sig == c["excludes_zero"],
            }
        )
    return pd.DataFrame(rows)
