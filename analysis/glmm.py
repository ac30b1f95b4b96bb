"""Recognition as a logistic mixed model, beside the ANOVA of recognition rates.

Recognition is binary per trial; the paper's ANOVA runs on per-cell rates. This model keeps
the trials: ``logit P(recognised) = method`` (treatment coding, the first method level as
reference) with random intercepts for participants and for stimuli, fitted by statsmodels'
``BinomialBayesMixedGLM`` (variational Bayes). A contrast is "credible" when its 95 %
posterior interval (mean ± 1.96 SD) excludes 0. Mean-field variational Bayes tends to make
posterior SDs too small; read borderline cases with care.

>>> fit = recognition_glmm(scores, "method", reference="baseline")   # doctest: +SKIP
>>> fit.contrasts                                                      # doctest: +SKIP
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import pandas as pd

__all__ = ["GlmmFit", "recognition_glmm", "compare_with_anova"]


@dataclass
class GlmmFit:
    terms: pd.DataFrame          # term, estimate (log-odds), sd, odds_ratio, ci_low, ci_high
    contrasts: pd.DataFrame      # A, B, difference (log-odds B − A), sd, ci, credible
    variance: pd.DataFrame       # component, sd (of the random intercepts), interval
    n_trials: int
    n_participants: int
    n_stimuli: int


def recognition_glmm(trials: pd.DataFrame, factor: str = "method", reference: str | None = None,
                     outcome: str = "recognition", subject: str = "participant_id",
                     item: str = "stimulus_id", levels: list[str] | None = None) -> GlmmFit:
    """Fit the model to trial rows (one per response) with a 0/1 ``outcome``; ``levels``
    orders the factor's levels (default: sorted), the reference first."""
    from statsmodels.genmod.bayes_mixed_glm import BinomialBayesMixedGLM

    d = trials[[outcome, factor, subject, item]].copy()
    d[outcome] = d[outcome].astype(float)
    present = set(d[factor].astype(str))
    levels = [lv for lv in (levels or sorted(present)) if lv in present]
    reference = reference if reference in levels else levels[0]
    d["_level"] = pd.Categorical(d[factor].astype(str),
                                 categories=[reference, *[lv for lv in levels if lv != reference]])
    d["_subject"], d["_item"] = d[subject].astype(str), d[item].astype(str)
    model = BinomialBayesMixedGLM.from_formula(
        f"{outcome} ~ C(_level)", {"participant": "0 + C(_subject)", "stimulus": "0 + C(_item)"},
        d)
    res = model.fit_vb(rng=0)     # its starting SDs are random: seeded, same bytes
    names = ["intercept"] + [f"{lv} vs {reference}" for lv in d["_level"].cat.categories[1:]]
    mean, sd = np.asarray(res.fe_mean), np.asarray(res.fe_sd)
    terms = pd.DataFrame({"term": names, "estimate": mean, "sd": sd,
                          "odds_ratio": np.exp(mean), "ci_low": mean - 1.96 * sd,
                          "ci_high": mean + 1.96 * sd})
    # Contrasts between every pair of levels (B − A on the log-odds scale). Mean-field VB
    # treats the coefficients as independent, so the variances add.
    coef = {reference: (0.0, 0.0)}
    for lv, m, s in zip(d["_level"].cat.categories[1:], mean[1:], sd[1:], strict=True):
        coef[lv] = (float(m), float(s))
    rows = []
    for a, b in itertools.combinations(d["_level"].cat.categories, 2):
        diff = coef[b][0] - coef[a][0]
        s = float(np.hypot(coef[a][1], coef[b][1]))
        rows.append({"A": a, "B": b, "difference": diff, "sd": s, "ci_low": diff - 1.96 * s,
                     "ci_high": diff + 1.96 * s,
                     "credible": bool(diff - 1.96 * s > 0 or diff + 1.96 * s < 0)})
    vc_mean, vc_sd = np.asarray(res.vcp_mean), np.asarray(res.vcp_sd)
    variance = pd.DataFrame({"component": ["participant", "stimulus"],
                             "sd": np.exp(vc_mean), "sd_low": np.exp(vc_mean - 1.96 * vc_sd),
                             "sd_high": np.exp(vc_mean + 1.96 * vc_sd)})
    return GlmmFit(terms, pd.DataFrame(rows), variance, len(d), d["_subject"].nunique(),
                   d["_item"].nunique())


def compare_with_anova(fit: GlmmFit, posthoc: pd.DataFrame, alpha: float) -> pd.DataFrame:
    """Per pair of levels: the ANOVA's Bonferroni post hoc against the model's contrast."""
    rows = []
    for c in fit.contrasts.to_dict("records"):
        match = posthoc[((posthoc["A"] == c["A"]) & (posthoc["B"] == c["B"]))
                        | ((posthoc["A"] == c["B"]) & (posthoc["B"] == c["A"]))]
        p_adj = float(match["p_adj"].iloc[0]) if len(match) else float("nan")
        anova_sig = bool(p_adj < alpha) if len(match) else None
        rows.append({"A": c["A"], "B": c["B"], "anova_p_adj": p_adj,
                     "anova_significant": anova_sig,
                     "glmm_log_odds_difference": c["difference"],
                     "glmm_ci": f"[{c['ci_low']:.2f}, {c['ci_high']:.2f}]",
                     "glmm_credible": c["credible"],
                     "agree": None if anova_sig is None else anova_sig == c["credible"]})
    return pd.DataFrame(rows)
