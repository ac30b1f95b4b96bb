from __future__ import annotations

import pytest

from analysis.apa import apa_f, fmt_df, fmt_num, fmt_p
from analysis.measures import trial_scores
from analysis.simulate import PAPER_EFFECTS, SimulationEffects, simulate_raw


@pytest.mark.parametrize(
    "x, s",
    [
        (26.5312, "26.531"),
        (0.999, ".999"),
        (1.0041, "1.004"),
        (0.43, ".43"),
        (62.8110, "62.811"),
        (0.0, "0"),
    ],
)
def test_numbers_as_the_paper(x, s):
    assert fmt_num(x) == s


def test_sentences_as_the_paper():
    row = dict(
        F=0.2641,
        df1=3,
        df2=33,
        df1_corrected=2.7761,
        df2_corrected=30.5400,
        p=0.85,
        p_corrected=0.8362,
        correction="gg",
        np2=0.02,
    )
    assert apa_f(row) == "F(2.776, 30.54) = .264, p = .836*"
    row.update(correction="none", F=26.531, df1=2, df2=22, p=0.00001)
    assert apa_f(row) == "F(2, 22) = 26.531, p < .001"
    assert fmt_df(74.057) == "74.057" and fmt_p(0.0069) == "p = .007"


def test_simulation_hits_its_targets(mm23):
    raw = simulate_raw(mm23, n_participants=200, seed=3)
    s = trial_scores(raw, mm23)
    means = (
        s[s.role != "human"]
        .groupby(["media", "method"])[["recognition", "intensity", "appeal"]]
        .mean()
    )
    for media in ("video", "image"):
        for method in ("baseline", "interpolation", "blendshape"):
            for measure, tol in (("recognition", 0.03), ("intensity", 0.15), ("appeal", 0.15)):
                target = PAPER_EFFECTS.means[media][measure][method]
                assert means.loc[(media, method), measure] == pytest.approx(target, abs=tol)
    assert raw.groupby("media")["participant_id"].nunique().to_dict() == {
        "image": 100,
        "video": 100,
    }


def test_simulation_is_seeded(mm23):
    a = simulate_raw(mm23, 4, seed=11)
    assert a.equals(simulate_raw(mm23, 4, seed=11))
    assert not a.equals(simulate_raw(mm23, 4, seed=12))


def test_effects_change_the_data(mm23):
    flat = {
        m: {
            q: {
                k: (0.3 if q == "recognition" else 4.0)
                for k in ("human", "baseline", "interpolation", "blendshape")
            }
            for q in ("recognition", "intensity", "appeal")
        }
        for m in ("video", "image")
    }
    s = trial_scores(simulate_raw(mm23, 60, seed=5, effects=SimulationEffects(means=flat)), mm23)
    by = s[s.role != "human"].groupby("method")["recognition"].mean()
    assert by.max() - by.min() < 0.05
