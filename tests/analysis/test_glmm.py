"""The binomial GLMM (Laplace, as lme4's glmer) against lme4 on cbpp; the report's model of
recognition and its comparison with the ANOVA."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import REFS, _need

from analysis.glmm import glmm_binomial
from analysis.plan import run_plan
from analysis.recognition import compare_with_anova, recognition_glmm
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
                rows.append(
                    {
                        "recognition": float(rng.random() < p),
                        "method": lv,
                        "participant_id": f"p{s}",
                        "stimulus_id": f"{lv}{i}",
                    }
                )
    return pd.DataFrame(rows)


def test_recovers_a_known_effect_and_finds_none_where_none_is():
    fit = recognition_glmm(_trials(1.5), reference="a")
    c = fit.contrasts.iloc[0]
    assert (c["A"], c["B"]) == ("a", "b") and c["excludes_zero"] and c["p"] < 0.05
    assert abs(c["difference"] - 1.5) < 0.5
    assert fit.n_participants == 20 and fit.n_stimuli == 30
    null = recognition_glmm(_trials(0.0, seed=3), reference="a")
    assert not null.contrasts.iloc[0]["excludes_zero"]
    # The same data give the same numbers.
    again = recognition_glmm(_trials(1.5), reference="a")
    pd.testing.assert_frame_equal(fit.terms, again.terms)


def test_plan_reports_the_model_beside_the_anova():
    protocol = load_protocol(PROTOCOL)
    res = run_plan(simulate_raw(protocol, n_participants=12, seed=4), protocol)
    assert set(res.glmm) == {("per_media", "media=video"), ("per_media", "media=image")}
    fit, cmp = res.glmm[("per_media", "media=video")]
    assert set(zip(cmp["A"], cmp["B"], strict=True)) == {
        ("baseline", "interpolation"),
        ("baseline", "blendshape"),
        ("interpolation", "blendshape"),
    }
    assert cmp["anova_p_adj"].notna().all()
    # The paper's effects: both solutions above the baseline, in both analyses.
    for b in ("interpolation", "blendshape"):
        row = cmp[(cmp["A"] == "baseline") & (cmp["B"] == b)].iloc[0]
        assert row["glmm_log_odds_difference"] > 0 and row["glmm_excludes_zero"]
    posthoc = pd.DataFrame({"A": ["a"], "B": ["b"], "p_adj": [0.01]})
    small = compare_with_anova(recognition_glmm(_trials(1.5), reference="a"), posthoc, 0.05)
    assert bool(small.iloc[0]["agree"])


def _cbpp():
    data = pd.read_csv(_need(REFS / "glmm_cbpp_binomial.csv"))
    ref = json.loads(_need(REFS / "glmm_cbpp_binomial.json").read_text())["expected"]
    return data, ref[0], ref[1]


def test_cbpp_equals_glmer():
    """lme4 tests/testthat/test-glmer.R (gm1, Laplace): fixed effects to 5e-4 relative, the
    herd variance to 6e-4 (the case's stated tolerances)."""
    data, lme4, _ = _cbpp()
    fit = glmm_binomial(data, "y", ["period"], ["herd"])
    est = fit.fixed.set_index("term")["estimate"]
    assert list(est.index) == ["(Intercept)", "period2", "period3", "period4"]
    for term, value in lme4["fixed"].items():
        assert est[term] == pytest.approx(value, rel=lme4["fixed_tolerance_relative"]), term
    assert fit.random["variance"].iloc[0] == pytest.approx(
        lme4["herd_variance"], rel=lme4["herd_variance_tolerance_relative"]
    )
    assert fit.random["sd"].iloc[0] == pytest.approx(lme4["theta"], rel=6e-4)
    assert fit.n == 842 and fit.converged


def test_cbpp_log_likelihood_as_glmer_defines_it():
    """The rows are Bernoulli; glmer's AIC of the same animals aggregated into herd × period
    counts (194.0527, 5 parameters) is ours once the binomial coefficients are added."""
    from scipy.special import gammaln

    data, lme4, _ = _cbpp()
    fit = glmm_binomial(data, "y", ["period"], ["herd"])
    assert fit.aic == pytest.approx(-2 * fit.loglik + 2 * 5)
    g = data.groupby(["herd", "period"])["y"].agg(["sum", "count"])
    log_choose = (
        gammaln(g["count"] + 1) - gammaln(g["sum"] + 1) - gammaln(g["count"] - g["sum"] + 1)
    ).sum()
    aic_aggregated = -2 * (fit.loglik + log_choose) + 2 * lme4["aggregated_fit_only"]["aic_df"]
    assert aic_aggregated == pytest.approx(lme4["aggregated_fit_only"]["aic"], abs=5e-4)


def test_cbpp_standard_errors_equal_glmers():
    """glmer's printed SEs (0.2312, 0.3032, 0.3228, 0.4220, 4 digits) within 2e-4: its
    Hessian is taken over its own deviance function, which starts PIRLS from the stage-1
    linear predictor and stops at tolPwrss; the default route evaluates that function. The
    z values are glmer's to 0.002 (it printed them at slightly other estimates)."""
    data, _, printed = _cbpp()
    fit = glmm_binomial(data, "y", ["period"], ["herd"])
    assert fit.se_route == "glmer"
    tab = fit.fixed.set_index("term")
    for term, value in printed["fixed_se"].items():
        assert tab.loc[term, "se"] == pytest.approx(value, abs=2e-4), term
        assert tab.loc[term, "z"] == pytest.approx(printed["z"][term], abs=2e-3), term
    assert np.allclose(tab["z"], tab["estimate"] / tab["se"])


def test_cbpp_other_se_routes():
    """The converged Hessian is the glmm package's (0.6.2, its printed summary of the same
    model); glmer's own differs from it by up to 0.0054, more than the routes' tolerance,
    so the test tells the two apart. RX treats θ as known."""
    data, _, printed = _cbpp()
    exact = glmm_binomial(data, "y", ["period"], ["herd"], se="exact")
    se = exact.fixed.set_index("term")["se"]
    glmm_package = {"(Intercept)": 0.2325, "period2": 0.3066, "period3": 0.3266, "period4": 0.4274}
    for term, value in glmm_package.items():
        assert se[term] == pytest.approx(value, abs=6e-5), term
    assert max(abs(se[t] - printed["fixed_se"][t]) for t in se.index) > 0.004
    rx = glmm_binomial(data, "y", ["period"], ["herd"], se="rx")
    assert rx.se_route == "rx"
    assert rx.fixed.set_index("term")["se"].round(4).tolist() == [0.2279, 0.3054, 0.3260, 0.4288]
    with pytest.raises(ValueError, match="se must be one of"):
        glmm_binomial(data, "y", ["period"], ["herd"], se="hessian")


def test_a_variance_at_zero_falls_back_to_rx_as_glmer_does():
    """A grouping factor with no variance: θ sits on its bound, where glmer's Hessian is
    not usable and its vcov falls back to RX; ours says it did."""
    rng = np.random.default_rng(2)
    rows = [
        {"y": int(rng.random() < (0.6 if c == "b" else 0.4)), "cond": c, "subject": f"s{s}"}
        for s in range(30)
        for c in ("a", "b")
        for _ in range(10)
    ]
    fit = glmm_binomial(pd.DataFrame(rows), "y", ["cond"], ["subject"])
    assert fit.random["sd"].iloc[0] < 1e-4
    assert fit.se_route.startswith("rx (glmer's fallback")
    rx = glmm_binomial(pd.DataFrame(rows), "y", ["cond"], ["subject"], se="rx")
    np.testing.assert_allclose(fit.fixed["se"], rx.fixed["se"])


def test_crossed_groups_recover_both_variances():
    """Participants × items, crossed: both random-intercept variances and the effect come
    back near their true values (SD 0.8 and 0.5; effect 1.0), and the CLI writes the JSON
    contract."""
    rng = np.random.default_rng(5)
    subj, items = rng.normal(0, 0.8, 40), rng.normal(0, 0.5, 40)
    rows = []
    for s in range(40):
        for i in range(40):
            lv = "b" if i % 2 else "a"
            eta = -0.3 + (1.0 if lv == "b" else 0.0) + subj[s] + items[i]
            rows.append(
                {
                    "y": int(rng.random() < 1 / (1 + np.exp(-eta))),
                    "cond": lv,
                    "subject": f"s{s}",
                    "item": f"i{i}",
                }
            )
    data = pd.DataFrame(rows)
    fit = glmm_binomial(data, "y", ["cond"], ["subject", "item"])
    sd = dict(zip(fit.random["group"], fit.random["sd"], strict=True))
    assert sd["subject"] == pytest.approx(0.8, abs=0.25) and sd["item"] == pytest.approx(
        0.5, abs=0.25
    )
    assert fit.fixed.set_index("term").loc["condb", "estimate"] == pytest.approx(1.0, abs=0.4)
    out = fit.to_json()
    assert set(out) == {"method", "fixed", "random", "loglik", "aic", "n"}
    assert out["method"] == "laplace" and [r["term"] for r in out["fixed"]] == [
        "(Intercept)",
        "condb",
    ]
    assert [r["group"] for r in out["random"]] == ["subject", "item"]


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda d: d.assign(y=d["y"] * 2), "must be 0 or 1"),
        (lambda d: d.drop(columns="herd"), "missing column"),
        (lambda d: d.assign(period="1"), "needs at least 2 levels"),
        (lambda d: d.assign(herd=None), "is empty"),
    ],
)
def test_bad_data_is_named(change, message):
    from analysis._design import DesignError

    data, _, _ = _cbpp()
    with pytest.raises(DesignError, match=message):
        glmm_binomial(change(data), "y", ["period"], ["herd"])


def test_cli_glmm_json_and_errors(tmp_path, capsys):
    from emostudy.cli import main

    path = _need(REFS / "glmm_cbpp_binomial.csv")
    out = tmp_path / "fit.json"
    assert (
        main(
            [
                "glmm",
                str(path),
                "--dv",
                "y",
                "--fixed",
                "period",
                "--groups",
                "herd",
                "--json",
                str(out),
            ]
        )
        == 0
    )
    fit = json.loads(out.read_text())
    assert fit["n"] == 842 and fit["fixed"][1]["term"] == "period2"
    assert fit["random"] == [{"group": "herd", "variance": pytest.approx(0.41246, rel=6e-4)}]
    assert (
        main(
            [
                "glmm",
                str(path),
                "--dv",
                "period",
                "--fixed",
                "y",
                "--groups",
                "herd",
                "--json",
                str(tmp_path / "no.json"),
            ]
        )
        == 2
    )
    assert "glmm_cbpp_binomial.csv: column 'period' must be 0 or 1" in capsys.readouterr().err
    assert not (tmp_path / "no.json").exists()


def test_variational_bayes_stays_an_option():
    fit = recognition_glmm(_trials(1.5), reference="a", method="vb")
    assert fit.method == "vb" and fit.contrasts.iloc[0]["difference"] > 0.5
    with pytest.raises(ValueError, match="laplace"):
        recognition_glmm(_trials(1.5), reference="a", method="pql")


def test_complete_separation_is_named_and_the_report_still_stands(tmp_path):
    """A level never (or always) recognised has no finite log-odds: the fit says so, and
    the plan keeps its ANOVAs with the model's section saying why there is none."""
    from analysis._design import DesignError

    trials = _trials(1.5)
    trials.loc[trials["method"] == "a", "recognition"] = 0.0
    with pytest.raises(DesignError, match="method = a: its effect is not estimable"):
        glmm_binomial(trials, "recognition", ["method"], ["participant_id", "stimulus_id"])
    protocol = load_protocol(PROTOCOL)
    raw = simulate_raw(protocol, n_participants=12, seed=4)
    raw.loc[(raw["method"] == "baseline") & (raw["media"] == "video"), "response_expression"] = (
        "other"
    )
    res = run_plan(raw, protocol)
    fit, why = res.glmm[("per_media", "media=video")]
    assert fit is None and "method = baseline" in why
    assert res.glmm[("per_media", "media=image")][0] is not None
    from analysis.report import write_report

    html = write_report(res, tmp_path / "report", {"path": "raw.csv"}).read_text()
    assert "Not fitted: " in html and "complete separation" in html
