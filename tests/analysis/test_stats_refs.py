"""Every number of every case in ../shared/stats-refs, to the precision its source printed.

Each block names the program that printed it (JASP, car, afex, ez, rstatix, statsmodels,
pingouin quoting JASP/JAMOVI); see the case's JSON for the repository, commit and lines.
"""

from __future__ import annotations

import pytest
from refcheck import check, printed_tolerance

from analysis import build_design, pairwise_tests, rm_anova
from analysis.anova import anova_from_design, subject_error
from analysis.apa import apa_f
from analysis.assumptions import outliers_by_cell, shapiro_by_cell


def table(data, j, **kw):
    d = j["design"]
    return rm_anova(data, d["dv"], d["subject"], d["within"], d["between"], **kw).set_index(
        "effect"
    )


def test_field_attitude_jasp_anova_and_sphericity(ref):
    data, j = ref("field_attitude_2within")
    t = table(data, j)
    anova, sph = j["expected"][0]["anova"], j["expected"][1]["sphericity"]
    for eff, e in anova.items():
        r = t.loc[eff]
        for key, ours in [
            ("SS", r.SS),
            ("df", r.df1),
            ("MS", r.MS),
            ("F", r.F),
            ("p", r.p),
            ("df_GG", r.df1_gg),
            ("MS_GG", r.SS / r.df1_gg),
            ("p_GG", r.p_gg),
            ("df_HF", r.df1_hf),
            ("MS_HF", r.SS / r.df1_hf),
            ("p_HF", r.p_hf),
            ("SS_error", r.SS_error),
            ("df_error", r.df2),
            ("MS_error", r.MS_error),
            ("df_error_GG", r.df2_gg),
            ("df_error_HF", r.df2_hf),
        ]:
            check(ours, e[key], f"JASP {eff} {key}")
    for eff, e in sph.items():
        r = t.loc[eff]
        for key, ours in [
            ("W", r.mauchly_W),
            ("chi2", r.mauchly_chi2),
            ("df", r.mauchly_df),
            ("p", r.mauchly_p),
            ("eps_GG", r.eps_gg),
            ("eps_HF", r.eps_hf),
            ("eps_LB", r.eps_lb),
        ]:
            check(float(ours), e[key], f"JASP sphericity {eff} {key}")
    resid = subject_error(build_design(data, "value", "subject", ["drink", "imagery"]))
    for key, e in j["expected"][0]["between_subjects_residual"].items():
        if key != "source_lines":
            check(resid[key], e, f"JASP residual {key}")


def _pair_lookup(ph):
    out = {}
    for r in ph.itertuples():
        out[(r.A.lower(), r.B.lower())] = (r, 1)
        out[(r.B.lower(), r.A.lower())] = (r, -1)
    return out


@pytest.mark.parametrize("block", ["drink", "imagery", "drink:imagery cells"])
def test_field_attitude_jasp_posthoc(ref, block):
    data, j = ref("field_attitude_2within")
    expected = j["expected"][2]["posthoc"][block]
    effect = ["drink", "imagery"] if "cells" in block else block
    ph = pairwise_tests(data, "value", "subject", effect=effect, within=["drink", "imagery"])
    assert len(ph) == len(expected)
    pairs = _pair_lookup(ph)
    for e in expected:
        r, sign = pairs[(e["A"].lower(), e["B"].lower())]
        what = f"JASP post hoc {e['A']} - {e['B']}"
        check(sign * r.mean_diff, e["mean_diff"], f"{what} mean_diff")
        check(r.SE, e["SE"], f"{what} SE")
        check(sign * r.t, e["t"], f"{what} t")
        check(r.df, e["df"], f"{what} df")
        check(r.p_bonferroni, e["p_bonferroni"], f"{what} p_bonf")
        check(r.p_holm, e["p_holm"], f"{what} p_holm")
        check(sign * r.cohen_d, e["cohen_d"], f"{what} cohen_d")


def test_field_attitude_apa_strings(ref):
    data, j = ref("field_attitude_2within")
    t = table(data, j)
    for eff, s in j["expected"][3]["apa_strings"].items():
        assert apa_f(t.loc[eff].to_dict(), style="apa") == s


def test_field_looks_personality_ez_jasp_apa(ref):
    data, j = ref("field_looks_personality_mixed")
    t = table(data, j)
    for eff, e in j["expected"][0]["anova"].items():
        r = t.loc[eff]
        for key, ours in [
            ("DFn", r.df1),
            ("DFd", r.df2),
            ("SSn", r.SS),
            ("SSd", r.SS_error),
            ("F", r.F),
            ("p", r.p),
            ("ges", r.ges),
        ]:
            check(ours, e[key], f"ez {eff} {key}")
        if "W" in e:
            for key, ours in [
                ("W", r.mauchly_W),
                ("p_W", r.mauchly_p),
                ("GGe", r.eps_gg),
                ("p_GG", r.p_gg),
                ("HFe", r.eps_hf),
                ("p_HF", r.p_hf),
            ]:
                check(ours, e[key], f"ez {eff} {key}")
    between = j["expected"][1]["between"]
    g = t.loc["gender"]
    for key, ours in [("SS", g.SS), ("df", g.df1), ("MS", g.MS), ("F", g.F), ("p", g.p)]:
        check(ours, between["gender"][key], f"JASP between gender {key}")
    for key, ours in [("SS", g.SS_error), ("df", g.df2), ("MS", g.MS_error)]:
        check(ours, between["Residuals"][key], f"JASP between residual {key}")
    for eff, s in j["expected"][2]["apa_strings"].items():
        assert apa_f(t.loc[eff].to_dict(), style="apa") == s


def test_obk_car_type2(ref):
    data, j = ref("obk_mixed_2between_2within")
    d = j["design"]
    design = build_design(data, d["dv"], d["subject"], d["within"], d["between"])
    t = anova_from_design(design, ss_type=2, include_intercept=True).set_index("effect")
    block = j["expected"][0]
    for eff, (ss, df1, sse, df2, F, p) in block["univariate_typeII"].items():
        r = t.loc[eff]
        for key, ours, e in [
            ("SS", r.SS, ss),
            ("df", r.df1, df1),
            ("SS_error", r.SS_error, sse),
            ("den df", r.df2, df2),
            ("F", r.F, F),
            ("p", r.p, p),
        ]:
            check(ours, e, f"car type II {eff} {key}")
    for eff, e in block["sphericity"].items():
        r = t.loc[eff]
        for key, ours in [
            ("W", r.mauchly_W),
            ("p_mauchly", r.mauchly_p),
            ("eps_GG", r.eps_gg),
            ("p_GG", r.p_gg),
            ("eps_HF", r.eps_hf),
            ("p_HF", r.p_hf),
        ]:
            check(ours, e[key], f"car {eff} {key}")


def test_obk_afex_type3(ref):
    data, j = ref("obk_mixed_2between_2within")
    block = j["expected"][1]["anova_typeIII_uncorrected"]
    t = table(data, j, ss_type=3, observed=["gender"], correction="none")
    assert list(t.index) == block["terms"]
    for i, eff in enumerate(block["terms"]):
        r = t.loc[eff]
        for key, ours in [
            ("num_df", r.df1),
            ("den_df", r.df2),
            ("MSE", r.MS_error),
            ("F", r.F),
            ("ges_observed_gender", r.ges),
            ("p", r.p),
        ]:
            check(ours, block[key][i], f"afex {eff} {key}")
    gg = table(data, j, ss_type=3, correction="gg")
    printed = j["expected"][2]
    for eff, s in printed["GG_df"].items():
        r = gg.loc[eff]
        assert f"{r.df1_corrected:.2f}, {r.df2_corrected:.2f}" == s, eff
    for eff, s in printed["p_GG_printed"].items():
        p = gg.loc[eff, "p_corrected"]
        assert ("<.001" if p < 0.001 else f"{p:.3f}".lstrip("0")) == s, eff


def test_field_tutor_ez_and_bonferroni(ref):
    data, j = ref("field_tutor_1within")
    r = table(data, j).loc["tutor"]
    e = j["expected"][0]["anova"]["tutor"]
    for key, ours in [
        ("DFn", r.df1),
        ("DFd", r.df2),
        ("SSn", r.SS),
        ("SSd", r.SS_error),
        ("F", r.F),
        ("p", r.p),
        ("ges", r.ges),
        ("W", r.mauchly_W),
        ("p_W", r.mauchly_p),
        ("GGe", r.eps_gg),
        ("p_GG", r.p_gg),
        ("HFe", r.eps_hf),
        ("p_HF", r.p_hf),
    ]:
        check(ours, e[key], f"ez tutor {key}")
    ph = pairwise_tests(data, "value", "subject", effect="tutor", within="tutor")
    for pair, p in j["expected"][0]["bonferroni_paired_p_3dp"].items():
        a, b = pair.split("-")
        row = ph[(a == ph.A) & (b == ph.B)].iloc[0]
        assert round(row.p_bonferroni, 3) == p, pair


def test_maxwell_delaney_table(ref):
    data, j = ref("md_12_1_2within")
    t = table(data, j)
    for eff, e in j["expected"][0]["anova"].items():
        r = t.loc[eff]
        for key, ours in [
            ("SS", r.SS),
            ("SS_error", r.SS_error),
            ("df", r.df1),
            ("df_error", r.df2),
            ("F_2dp", r.F),
        ]:
            check(ours, e[key], f"M&D {eff} {key}")


def test_pingouin_mixed_jasp_jamovi(ref):
    data, j = ref("pingouin_mixed_1between_1within")
    t = table(data, j)
    e = j["expected"][0]
    for i, eff in enumerate(e["anova"]["terms"]):
        r = t.loc[eff]
        for key, ours in [
            ("SS", r.SS),
            ("DF1", r.df1),
            ("DF2", r.df2),
            ("F", r.F),
            ("np2", r.np2),
            ("n2", r.n2),
            ("ng2", r.ges),
        ]:
            check(ours, e["anova"][key][i], f"JASP/JAMOVI {eff} {key}")
    check(t.loc["time", "eps_gg"], e["sphericity"]["eps_GG_JAMOVI"], "JAMOVI eps GG")
    check(t.loc["time", "p_gg"], e["sphericity"]["p_GG_2dp"], "JAMOVI p GG")


def test_pingouin_rm_anova2_jamovi_ez(ref):
    data, j = ref("pingouin_rm_anova2_2within")
    t = table(data, j)
    for eff, e in j["expected"][0]["anova"].items():
        r = t.loc[eff]
        eps = 1.0 if r.df1 == 1 else r.eps_gg  # JAMOVI prints ε = 1 for one-df effects
        for key, ours in [
            ("MS", r.MS),
            ("F", r.F),
            ("ng2", r.ges),
            ("eps", eps),
            ("n2", r.n2),
            ("np2", r.np2),
        ]:
            check(ours, e[key], f"JAMOVI {eff} {key}")
    ez = j["expected"][1]
    for eff, e in ez["epsilon"].items():
        check(t.loc[eff, "eps_gg"], e["GG"], f"ez {eff} GG")
        check(min(t.loc[eff, "eps_hf"], 1.0), e["HF"], f"ez {eff} HF (capped, as quoted)")
    for eff, e in ez["sphericity"].items():
        r = t.loc[eff]
        check(r.mauchly_W, e["W_3dp"], f"{eff} W")
        check(r.mauchly_p, e["p"], f"{eff} Mauchly p")
        if "chi2_3dp_from_docstring" in e:
            check(r.mauchly_chi2, e["chi2_3dp_from_docstring"], f"{eff} chi2")
        assert r.df1 == e["df"]


def test_statsmodels_ez_three_two_one_way(ref):
    data, j = ref("statsmodels_3within")
    e = j["expected"][0]
    for name, rows, within in [
        ("three_way", slice(None), ["A", "B", "D"]),
        ("two_way_rows_0_47_A_B", slice(0, 48), ["A", "B"]),
        ("one_way_rows_0_15_B", slice(0, 16), ["B"]),
    ]:
        t = rm_anova(data.iloc[rows], "value", "subject", within).set_index("effect")
        for eff, vals in e[name].items():
            if eff == "fields":
                continue
            r = t.loc[eff]
            for key, ours, ex in zip(
                ["df1", "df2", "F", "p"], [r.df1, r.df2, r.F, r.p], vals, strict=True
            ):
                check(ours, ex, f"ez {name} {eff} {key}")


def test_toothgrowth_rstatix(ref):
    data, j = ref("toothgrowth_2within")
    t = table(data, j)
    for eff, e in j["expected"][0]["anova"].items():
        r = t.loc[eff]
        for key, ours in [("DFn", r.df1), ("DFd", r.df2), ("F", r.F), ("p", r.p), ("ges", r.ges)]:
            check(ours, e[key], f"rstatix {eff} {key}")
        if "W" in e:
            for key, ours in [
                ("W", r.mauchly_W),
                ("p_W", r.mauchly_p),
                ("GGe", r.eps_gg),
                ("p_GG", r.p_gg),
                ("HFe", r.eps_hf),
                ("p_HF", r.p_hf),
            ]:
                check(ours, e[key], f"rstatix {eff} {key}")
            check(r.df1_gg, e["DF_GG"][0], f"{eff} GG df1")
            check(r.df2_gg, e["DF_GG"][1], f"{eff} GG df2")
            # rstatix multiplies the df by the *uncapped* HF ε (its p uses the capped one).
            check(r.df1 * r.eps_hf, e["DF_HF"][0], f"{eff} HF df1")
            check(r.df2 * r.eps_hf, e["DF_HF"][1], f"{eff} HF df2")


def test_weightloss_rstatix(ref):
    data, j = ref("weightloss_3within")
    e = j["expected"][0]
    within = ["diet", "exercises", "time"]
    t = rm_anova(data, "value", "subject", within).set_index("effect")
    for eff, ex in e["anova_auto_corrected"].items():
        r = t.loc[eff]
        if "note" in ex:
            # rstatix rounds Mauchly's p to .050 before testing p <= .05; it is .050017, so
            # our auto rule (p < .05) keeps the uncorrected test. Its printed GG numbers:
            assert 0.05 < r.mauchly_p < 0.0501 and r.correction == "none"
            df1, df2, p = r.df1_gg, r.df2_gg, r.p_gg
        else:
            df1, df2, p = r.df1_corrected, r.df2_corrected, r.p_corrected
        for key, ours in [("DFn", df1), ("DFd", df2), ("F", r.F), ("p", p), ("ges", r.ges)]:
            check(ours, ex[key], f"rstatix {eff} {key}")
    for diet, effects in e["simple_two_way_exercises_x_time_by_diet"].items():
        if diet == "fields":
            continue
        sub = rm_anova(data[data.diet == diet], "value", "subject", ["exercises", "time"])
        sub = sub.set_index("effect")
        for eff, vals in effects.items():
            r = sub.loc[eff]
            for key, ours, ex in zip(
                ["DFn", "DFd", "F", "p", "ges"],
                [r.df1_corrected, r.df2_corrected, r.F, r.p_corrected, r.ges],
                vals,
                strict=True,
            ):
                check(ours, ex, f"simple two-way diet={diet} {eff} {key}")
    for cell, vals in e["simple_main_effect_time"].items():
        levels = dict(kv.split("=") for kv in cell.split(","))
        sub = data[(data.diet == levels["diet"]) & (data.exercises == levels["exercises"])]
        r = rm_anova(sub, "value", "subject", "time").set_index("effect").loc["time"]
        for key, ours, ex in zip(
            ["DFn", "DFd", "F", "p", "ges"],
            [r.df1_corrected, r.df2_corrected, r.F, r.p_corrected, r.ges],
            vals,
            strict=True,
        ):
            if cell == "diet=no,exercises=no" and key == "F":
                # The tutorial printout (a secondary source) shows 1.32 for F = 1.3251; its p
                # (.286) and ges (.075) match ours as rounded, so allow one unit here.
                assert abs(ours - ex) < 0.01
                continue
            check(ours, ex, f"simple main effect {cell} {key}")
    sw = shapiro_by_cell(data, "value", "subject", within)
    for diet, ex_, time, w, p in e["shapiro_by_cell_first6"]:
        row = sw[(sw.diet == diet) & (sw.exercises == ex_) & (sw.time == time)].iloc[0]
        check(row.W, w, f"Shapiro W {diet}/{ex_}/{time}")
        check(row.p, p, f"Shapiro p {diet}/{ex_}/{time}")
    out = outliers_by_cell(data, "value", "subject", within)
    got = sorted(
        (r.diet, r.exercises, r.time, str(r.subject), r.value, r.is_extreme)
        for r in out.itertuples()
    )
    want = sorted(
        (d, x, t_, s, v, False) for d, x, t_, s, v in e["outliers_is_outlier_none_extreme"]
    )
    assert [g[:4] for g in got] == [w[:4] for w in want]
    for g, w in zip(got, want, strict=True):
        check(g[4], w[4], f"outlier value {g[:4]}")
        assert bool(g[5]) is w[5]
    ph = pairwise_tests(
        data, "value", "subject", effect="time", within=within, by=["diet", "exercises"]
    )
    cell = ph[ph.by == "no, yes"]
    for pair, p in e["bonferroni_paired_time_at_diet_no_exercises_yes"].items():
        if pair == "note":
            continue
        a, b = pair.split("-")
        row = cell[(a == cell.A) & (b == cell.B)].iloc[0]
        # rstatix tests the pair within the diet=no, exercises=yes cell alone: df = n - 1.
        sub = data[(data.diet == "no") & (data.exercises == "yes")]
        alone = pairwise_tests(sub, "value", "subject", effect="time", within="time")
        alone = alone[(a == alone.A) & (b == alone.B)].iloc[0]
        # rstatix rounds p to 3 significant digits before adjusting (.000247 × 3 = .000741).
        check(min(float(f"{alone.p_unc:.3g}") * 3, 1.0), p, f"Bonferroni {pair} (rstatix way)")
        for ours in (alone.p_bonferroni, row.p_bonferroni):
            assert abs(ours - p) <= 3 * printed_tolerance(p), (pair, ours, p)  # m × ½ unit
