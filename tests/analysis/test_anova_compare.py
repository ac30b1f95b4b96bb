"""Agreement with pingouin and statsmodels on generated data, and invariance properties."""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
import pingouin as pg
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from statsmodels.stats.anova import AnovaRM

from analysis import pairwise_tests, rm_anova


def make_data(n: int, levels: dict[str, int], seed: int, between: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    cells = list(itertools.product(*[range(k) for k in levels.values()]))
    cov = np.full((len(cells), len(cells)), 0.4) + np.diag(rng.uniform(0.5, 2.0, len(cells)))
    rows = []
    for s in range(n):
        y = rng.multivariate_normal(np.arange(len(cells)) * 0.15, cov)
        for cell, v in zip(cells, y, strict=True):
            row = {"subject": f"s{s}", "value": v + (0.5 * (s % 2) if between else 0)}
            row.update({f: f"{f}{lv}" for f, lv in zip(levels, cell, strict=True)})
            if between:
                row["group"] = f"g{s % between}"
            rows.append(row)
    return pd.DataFrame(rows)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_one_way_matches_pingouin(seed):
    df = make_data(11, {"a": 4}, seed)
    ours = rm_anova(df, "value", "subject", "a").iloc[0]
    theirs = pg.rm_anova(
        df, dv="value", within="a", subject="subject", correction=True, detailed=True
    ).iloc[0]
    assert pytest.approx(theirs["F"], rel=1e-10) == ours.F
    assert ours.p == pytest.approx(theirs["p_unc"], rel=1e-10)
    assert ours.eps_gg == pytest.approx(theirs["eps"], rel=1e-10)
    assert ours.p_gg == pytest.approx(theirs["p_GG_corr"], rel=1e-10)
    assert ours.mauchly_W == pytest.approx(theirs["W_spher"], rel=1e-8)
    assert ours.mauchly_p == pytest.approx(theirs["p_spher"], rel=1e-8)
    assert ours.ges == pytest.approx(theirs["ng2"], rel=1e-10)


@pytest.mark.parametrize("seed", [4, 5])
def test_two_way_matches_pingouin(seed):
    df = make_data(9, {"a": 2, "b": 3}, seed)
    ours = rm_anova(df, "value", "subject", ["a", "b"]).set_index("effect")
    theirs = pg.rm_anova(df, dv="value", within=["a", "b"], subject="subject").set_index("Source")
    for eff in ("a", "b", "a * b"):
        o = ours.loc[eff.replace(" * ", ":")]
        assert pytest.approx(theirs.loc[eff, "F"], rel=1e-10) == o.F
        assert o.p == pytest.approx(theirs.loc[eff, "p_unc"], rel=1e-10)
        assert o.ges == pytest.approx(theirs.loc[eff, "ng2"], rel=1e-10)


@pytest.mark.parametrize("seed", [6, 7])
def test_mixed_matches_pingouin(seed):
    df = make_data(14, {"a": 3}, seed, between=2)
    ours = rm_anova(df, "value", "subject", "a", "group").set_index("effect")
    theirs = pg.mixed_anova(
        df, dv="value", within="a", between="group", subject="subject"
    ).set_index("Source")
    for eff, name in (("group", "group"), ("a", "a"), ("group:a", "Interaction")):
        assert ours.loc[eff, "F"] == pytest.approx(theirs.loc[name, "F"], rel=1e-10)
        assert ours.loc[eff, "p"] == pytest.approx(theirs.loc[name, "p_unc"], rel=1e-10)
        assert ours.loc[eff, "np2"] == pytest.approx(theirs.loc[name, "np2"], rel=1e-10)


@pytest.mark.parametrize("seed", [8, 9])
def test_three_way_matches_statsmodels(seed):
    df = make_data(10, {"a": 2, "b": 3, "c": 4}, seed)
    ours = rm_anova(df, "value", "subject", ["a", "b", "c"]).set_index("effect")
    theirs = AnovaRM(df, "value", "subject", within=["a", "b", "c"]).fit().anova_table
    for eff in theirs.index:
        o = ours.loc[eff]
        assert pytest.approx(theirs.loc[eff, "F Value"], rel=1e-9) == o.F
        assert o.p == pytest.approx(theirs.loc[eff, "Pr > F"], rel=1e-8, abs=1e-300)
        assert o.df2 == theirs.loc[eff, "Den DF"]


def test_posthoc_matches_pingouin_paired_bonferroni():
    df = make_data(12, {"a": 4}, 10)
    ours = pairwise_tests(df, "value", "subject", effect="a", within="a")
    theirs = pg.pairwise_tests(df, dv="value", within="a", subject="subject", padjust="bonf")
    for o, (_, t) in zip(ours.itertuples(), theirs.iterrows(), strict=True):
        assert (t["A"], t["B"]) == (o.A, o.B)
        assert o.t == pytest.approx(t["T"], rel=1e-10)
        assert o.p_bonferroni == pytest.approx(t["p_corr"], rel=1e-10)


levels_st = st.lists(st.integers(2, 4), min_size=1, max_size=3)


@settings(max_examples=25, deadline=None)
@given(levels=levels_st, seed=st.integers(0, 10_000), n=st.integers(5, 12))
def test_invariant_to_row_order_and_relabelling(levels, seed, n):
    factors = {f"f{i}": k for i, k in enumerate(levels)}
    df = make_data(n, factors, seed)
    base = rm_anova(df, "value", "subject", list(factors))
    shuffled = df.sample(frac=1.0, random_state=seed).reset_index(drop=True)
    relabel = shuffled.copy()
    for f in factors:
        mapping = {v: f"x{hash((v, seed)) % 997}_{v}" for v in relabel[f].unique()}
        relabel[f] = relabel[f].map(mapping)
    relabel["subject"] = "p" + relabel["subject"]
    for other in (
        rm_anova(shuffled, "value", "subject", list(factors)),
        rm_anova(relabel, "value", "subject", list(factors)),
    ):
        for col in ("F", "p", "eps_gg", "eps_hf", "ges", "mauchly_p"):
            np.testing.assert_allclose(
                other[col].astype(float),
                base[col].astype(float),
                rtol=1e-9,
                atol=1e-12,
                equal_nan=True,
            )


@settings(max_examples=30, deadline=None)
@given(levels=levels_st, seed=st.integers(0, 10_000), n=st.integers(3, 10))
def test_gg_epsilon_bounds(levels, seed, n):
    factors = {f"f{i}": k for i, k in enumerate(levels)}
    t = rm_anova(make_data(n, factors, seed), "value", "subject", list(factors))
    d_all = t.df2 / (n - 1)  # df2 = df_error_subjects × d
    multi, d = t[d_all > 1], d_all[d_all > 1]
    assert ((multi.eps_gg >= 1 / d - 1e-12) & (multi.eps_gg <= 1 + 1e-12)).all()
    assert (t.loc[t.sphericity == "untestable", "mauchly_p"].isna()).all()
    assert (t.loc[t.sphericity == "untestable", "correction"] == "gg").all()


def test_untestable_sphericity_is_reported_never_faked():
    # mm23-sized: 12 subjects, method(3) x character(4) x emotion(7): d = 36 > df_e = 11.
    df = make_data(12, {"method": 3, "character": 4, "emotion": 7}, 11)
    t = rm_anova(df, "value", "subject", ["method", "character", "emotion"]).set_index("effect")
    for eff in ("character:emotion", "method:emotion", "method:character:emotion"):
        assert t.loc[eff, "sphericity"] == "untestable"
        assert np.isnan(t.loc[eff, "mauchly_W"]) and np.isnan(t.loc[eff, "mauchly_p"])
        assert t.loc[eff, "correction"] == "gg"
        assert t.loc[eff, "p_corrected"] == t.loc[eff, "p_gg"]
    assert t.loc["method", "df1"] == 2 and t.loc["method", "df2"] == 22
    assert t.loc["emotion", "sphericity"] in ("met", "violated")


def test_output_columns_are_the_documented_ones():
    from analysis.anova import ANOVA_COLUMNS
    from analysis.posthoc import POSTHOC_COLUMNS

    df = make_data(6, {"a": 3}, 1, between=2)
    assert list(rm_anova(df, "value", "subject", "a", "group").columns) == ANOVA_COLUMNS
    assert (
        list(pairwise_tests(df, "value", "subject", "a", within="a", between="group").columns)
        == POSTHOC_COLUMNS
    )
