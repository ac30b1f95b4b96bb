"""The emostudy command end to end: simulate → analyze, anova, errors, determinism."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys

import pandas as pd
import pytest
from conftest import PROTOCOL, REFS

from analysis import rm_anova
from analysis.measures import cell_means, trial_scores
from emostudy.cli import main
from emostudy.rawcsv import read_raw_csv


def run(*args: str) -> int:
    return main([str(a) for a in args])


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    assert (
        run(
            "simulate",
            "--protocol",
            PROTOCOL,
            "--participants",
            24,
            "--seed",
            7,
            "--out",
            out / "raw.csv",
        )
        == 0
    )
    assert run("analyze", out / "raw.csv", "--protocol", PROTOCOL, "--out", out / "report") == 0
    return out


def test_report_contents(study, mm23):
    report = study / "report"
    html = (report / "index.html").read_text()
    assert "F(2, 22) = " in html and "data:image/png;base64," in html
    assert "p &lt; .001" in html and "p < ." not in html  # sentences are HTML-escaped
    for name in ("figure4_means", "figure5_confusion"):
        assert (report / "figures" / f"{name}.png").stat().st_size > 10_000
        assert (report / "figures" / f"{name}.svg").exists()
    data = json.loads((report / "anova.json").read_text())
    per_media = [a for a in data["analyses"] if a["id"] == "per_media"]
    assert len(per_media) == 6  # 3 measures × 2 media
    eff = {e["effect"]: e for e in per_media[0]["effects"]}
    assert set(eff) == {
        "method",
        "character",
        "emotion",
        "method:character",
        "method:emotion",
        "character:emotion",
        "method:character:emotion",
    }
    assert (eff["method"]["df1"], eff["method"]["df2"]) == (2, 22)
    assert eff["method:character:emotion"]["sphericity"] == "untestable"
    assert eff["method:character:emotion"]["mauchly_p"] is None
    assert eff["method:character:emotion"]["correction"] == "gg"
    # The report's numbers are the analysis of the raw CSV, recomputed here independently.
    raw = read_raw_csv(study / "raw.csv", mm23)
    scores = trial_scores(raw, mm23)
    video = cell_means(
        scores[scores.media == "video"], "recognition", ["method", "character", "emotion"]
    )
    direct = rm_anova(video, "value", "participant_id", ["method", "character", "emotion"])
    first = next(
        a for a in per_media if a["measure"] == "recognition" and a["split"] == {"media": "video"}
    )
    for ours, row in zip(first["effects"], direct.to_dict("records"), strict=True):
        assert ours["F"] == pytest.approx(row["F"], rel=1e-12)
        assert ours["p_corrected"] == pytest.approx(row["p_corrected"], rel=1e-12)
    mixed = next(a for a in data["analyses"] if a["id"] == "mixed")
    assert mixed["effects"][0]["effect"] == "media"
    ph = first["posthoc"]
    assert {(p["A"], p["B"]) for p in ph} == {
        ("baseline", "interpolation"),
        ("baseline", "blendshape"),
        ("interpolation", "blendshape"),
    }
    tables = {p.name for p in (report / "tables").iterdir()}
    assert "confusion.csv" in tables and "descriptives.csv" in tables


def test_same_inputs_same_bytes(study, tmp_path):
    assert (
        run(
            "simulate",
            "--protocol",
            PROTOCOL,
            "--participants",
            24,
            "--seed",
            7,
            "--out",
            tmp_path / "raw.csv",
        )
        == 0
    )
    assert (tmp_path / "raw.csv").read_bytes() == (study / "raw.csv").read_bytes()
    assert (
        run("analyze", tmp_path / "raw.csv", "--protocol", PROTOCOL, "--out", tmp_path / "report")
        == 0
    )

    def digest(folder):
        return {
            p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*"))
            if p.is_file()
        }

    assert digest(tmp_path / "report") == digest(study / "report")


def test_bad_csv_exits_2_and_writes_nothing(study, tmp_path, capsys):
    df = pd.read_csv(study / "raw.csv", dtype=str, keep_default_na=False)
    df.loc[10, "intensity"] = "8"
    bad = tmp_path / "bad.csv"
    df.to_csv(bad, index=False)
    out = tmp_path / "report"
    assert run("analyze", bad, "--protocol", PROTOCOL, "--out", out) == 2
    err = capsys.readouterr().err
    assert "row 12: field 'intensity': '8'" in err
    assert not out.exists() and not list(tmp_path.glob(".report*"))


def test_incomplete_participant(study, tmp_path, capsys):
    df = pd.read_csv(study / "raw.csv", dtype=str, keep_default_na=False)
    victim = df[(df.participant_id == "P003") & (df.role == "secondary")].index[:2]
    bad = tmp_path / "incomplete.csv"
    df.drop(index=victim).to_csv(bad, index=False)
    assert run("analyze", bad, "--protocol", PROTOCOL, "--out", tmp_path / "r1") == 2
    assert "lack values in some within cells: ['P003']" in capsys.readouterr().err
    assert (
        run("analyze", bad, "--protocol", PROTOCOL, "--out", tmp_path / "r2", "--drop-incomplete")
        == 0
    )
    assert "dropped incomplete participant(s) ['P003']" in capsys.readouterr().err
    data = json.loads((tmp_path / "r2" / "anova.json").read_text())
    assert any(a["dropped"] == ["P003"] for a in data["analyses"])


def test_anova_command_json(tmp_path, capsys):
    src = REFS / "obk_mixed_2between_2within.csv"
    if not src.exists():
        pytest.skip(f"{src} absent")
    out = tmp_path / "aov.json"
    assert (
        run(
            "anova",
            src,
            "--dv",
            "value",
            "--subject",
            "subject",
            "--within",
            "phase",
            "hour",
            "--between",
            "treatment",
            "gender",
            "--json",
            out,
        )
        == 0
    )
    effects = json.loads(out.read_text())["effects"]
    assert effects[0]["effect"] == "treatment"
    assert effects[-1]["effect"] == "treatment:gender:phase:hour"
    required = {
        "effect",
        "df1",
        "df2",
        "F",
        "p",
        "np2",
        "ges",
        "mauchly_W",
        "mauchly_p",
        "eps_gg",
        "eps_hf",
        "eps_lb",
        "p_gg",
        "p_hf",
        "correction",
        "p_corrected",
    }
    assert required <= set(effects[0])
    assert effects[0]["mauchly_W"] is None  # between effect: no sphericity
    assert run("anova", src, "--dv", "value", "--subject", "subject", "--within", "phaze") == 2
    assert "missing column(s) ['phaze']" in capsys.readouterr().err


def test_simulate_bad_effects_file(tmp_path, capsys):
    eff = tmp_path / "effects.yaml"
    eff.write_text("participant_sdd: 1\n")
    assert (
        run("simulate", "--protocol", PROTOCOL, "--effects", eff, "--out", tmp_path / "x.csv") == 2
    )
    assert "unknown key(s) ['participant_sdd']" in capsys.readouterr().err
    assert not (tmp_path / "x.csv").exists()


def test_console_script_runs():
    res = subprocess.run(
        [sys.executable, "-m", "emostudy", "--help"], capture_output=True, text=True, check=True
    )
    assert "analyze" in res.stdout and "anova" in res.stdout and "simulate" in res.stdout
