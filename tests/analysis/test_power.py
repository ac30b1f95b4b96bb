"""``emostudy power``: simulated studies through the real plan."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from analysis.power import effects_from_raw, power_analysis, write_power
from analysis.simulate import PAPER_EFFECTS, simulate_raw
from emostudy.cli import main
from emostudy.protocol import load_protocol

PROTOCOL = str(Path(__file__).resolve().parents[2] / "protocols" / "mm23.yaml")


@pytest.fixture(scope="module")
def mm23():
    return load_protocol(PROTOCOL)


def test_power_grows_with_n_and_covers_every_test(mm23, tmp_path):
    table = power_analysis(mm23, PAPER_EFFECTS, ns=[4, 24], sims=4, seed=1, workers=1)
    assert set(table.columns) >= {
        "n",
        "analysis",
        "measure",
        "split",
        "test",
        "power",
        "sims",
        "mc_se",
    }
    assert set(table["sims"]) == {4}
    main_effect = table[
        (table["test"] == "method")
        & (table["analysis"] == "per_media")
        & (table["measure"] == "recognition")
    ]
    by_n = main_effect.groupby("n")["power"].mean()
    # The paper's recognition effect (F ~ 26 at n = 24) is found every time at 24.
    assert by_n[24] == 1.0 and by_n[4] <= by_n[24]
    assert {"baseline vs interpolation", "baseline vs blendshape"} <= set(table["test"])
    out = write_power(table, tmp_path / "power")
    assert (out / "power.csv").is_file() and (out / "power.png").is_file()


def test_no_effect_gives_power_near_alpha(mm23):
    from dataclasses import replace

    flat = {
        media: {
            measure: {m: (0.3 if measure == "recognition" else 4.0) for m in v}
            for measure, v in d.items()
        }
        for media, d in PAPER_EFFECTS.means.items()
    }
    null = replace(
        PAPER_EFFECTS, means=flat, neutral_bias={k: 0.3 for k in PAPER_EFFECTS.neutral_bias}
    )
    table = power_analysis(mm23, null, ns=[12], sims=60, seed=2, workers=1)
    main_effect = table[(table["test"] == "method") & (table["analysis"] == "per_media")]
    # 6 tests × 60 simulations: at α = 0.05 the rejection rate's SE is 0.011, so a rate
    # outside 0.01–0.09 (±3.5 SE) says the tests are not at their level (seeded: 0.036).
    assert len(main_effect) == 6
    assert 0.01 <= main_effect["power"].mean() <= 0.09
    assert main_effect["power"].max() <= 0.2


def test_effects_from_raw_recover_the_means(mm23):
    raw = simulate_raw(mm23, n_participants=200, seed=3)
    eff = effects_from_raw(raw, mm23)
    for media in ("video", "image"):
        got = eff.means[media]["recognition"]
        want = PAPER_EFFECTS.means[media]["recognition"]
        for method in ("baseline", "interpolation", "blendshape"):
            assert abs(got[method] - want[method]) < 0.05


def test_cli_power_and_bad_input(tmp_path, capsys):
    raw = tmp_path / "raw.csv"
    raw.write_text("not,a,raw,csv\n1,2,3,4\n")
    assert (
        main(
            [
                "power",
                "--protocol",
                PROTOCOL,
                "--effect-from",
                str(raw),
                "--n",
                "6",
                "--sims",
                "1",
                "--out",
                str(tmp_path / "p"),
            ]
        )
        == 2
    )
    assert "raw.csv" in capsys.readouterr().err
    assert (
        main(
            [
                "power",
                "--protocol",
                PROTOCOL,
                "--n",
                "6",
                "--sims",
                "2",
                "--workers",
                "1",
                "--out",
                str(tmp_path / "p"),
            ]
        )
        == 0
    )
    assert (tmp_path / "p" / "power.csv").is_file()
    assert not np.isnan(float(capsys.readouterr().out.splitlines()[3].split()[-1]))


@pytest.mark.parametrize("n", [9, 12])
def test_batched_power_equals_the_one_at_a_time_path(mm23, n):
    """The batched plan gives each simulated study the p values run_plan gives its raw
    table (an odd n too: unequal conditions)."""
    from analysis.power import _p_values, _p_values_batch

    seeds = [3, 4, 5]
    batch = _p_values_batch((mm23, PAPER_EFFECTS, n, seeds))
    for tests, s in zip(batch, seeds, strict=True):
        one = {
            (r["analysis"], r["measure"], r["split"], r["test"]): r["p"]
            for r in _p_values((mm23, PAPER_EFFECTS, n, s))
        }
        got = {(r["analysis"], r["measure"], r["split"], r["test"]): r["p"] for r in tests}
        assert set(got) == set(one) and len(one) > 100
        for key, p in one.items():
            assert got[key] == pytest.approx(p, rel=1e-9, abs=1e-15), key
    table_b = power_analysis(mm23, PAPER_EFFECTS, ns=[n], sims=3, seed=1, workers=1)
    table_o = power_analysis(mm23, PAPER_EFFECTS, ns=[n], sims=3, seed=1, workers=1, batch=False)
    assert table_b.equals(table_o)
