"""The logistic mixed model of recognition and its comparison with the ANOVA."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from analysis.glmm import compare_with_anova, recognition_glmm
from analysis.plan import run_plan
from analysis.simulate import simulate_raw
from emostudy.protocol import load_protocol

PROTOCOL = Path(__file__).resolve().parents[2] / "protocols" / "mm23.yaml"


def _trials(effect: float, n_subjects: int = 20, seed: int = 0) -> pd.DataFrame:
    """Binary trials with a known log-odds effect of level 'b' over 'a' and random
    intercepts for subjects and items."""
    rng = np.random.default_rng(seed)
    rows = []
    subj = rng.normal(0, 0.5, n_subjects)
    items = {lv: rng.normal(0, 0.5, 15) for lv in ("a", "b")}
    for s in range(n_subjects):
        for lv, shift in (("a", 0.0), ("b", effect)):
            for i, u in enumerate(items[lv]):
                p = 1 / (1 + np.exp(-(-0.5 + shift + subj[s] + u)))
                rows.append({"recognition": float(rng.random() < p), "method": lv,
                             "participant_id": f"p{s}", "stimulus_id": f"{lv}{i}"})
    return pd.DataFrame(rows)


def test_recovers_a_known_effect_and_finds_none_where_none_is():
    fit = recognition_glmm(_trials(1.5), reference="a")
    c = fit.contrasts.iloc[0]
    assert (c["A"], c["B"]) == ("a", "b") and c["credible"]
    assert abs(c["difference"] - 1.5) < 0.5
    assert fit.n_participants == 20 and fit.n_stimuli == 30
    null = recognition_glmm(_trials(0.0, seed=3), reference="a")
    assert not null.contrasts.iloc[0]["credible"]
    # Seeded: the same data give the same numbers.
    again = recognition_glmm(_trials(1.5), reference="a")
    pd.testing.assert_frame_equal(fit.terms, again.terms)


def test_plan_reports_the_model_beside_the_anova():
    protocol = load_protocol(PROTOCOL)
    res = run_plan(simulate_raw(protocol, n_participants=12, seed=4), protocol)
    assert set(res.glmm) == {("per_media", "media=video"), ("per_media", "media=image")}
    fit, cmp = res.glmm[("per_media", "media=video")]
    assert set(zip(cmp["A"], cmp["B"], strict=True)) == {
        ("baseline", "interpolation"), ("baseline", "blendshape"),
        ("interpolation", "blendshape")}
    assert cmp["anova_p_adj"].notna().all()
    # The paper's effects: both solutions above the baseline, in both analyses.
    for b in ("interpolation", "blendshape"):
        row = cmp[(cmp["A"] == "baseline") & (cmp["B"] == b)].iloc[0]
        assert row["glmm_log_odds_difference"] > 0 and row["glmm_credible"]
    posthoc = pd.DataFrame({"A": ["a"], "B": ["b"], "p_adj": [0.01]})
    small = compare_with_anova(recognition_glmm(_trials(1.5), reference="a"), posthoc, 0.05)
    assert bool(small.iloc[0]["agree"])
