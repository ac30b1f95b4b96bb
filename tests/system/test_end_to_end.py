"""The whole study, small: build → serve (a real server process) → perceiving bots →
export → report; the report's numbers are those of `emostudy analyze` on the export."""

from __future__ import annotations

import json

import pytest
from apphelpers import write_small_protocol

from emostudy.cli import main
from emostudy.demo import run_demo
from emostudy.rawcsv import read_raw_csv
from stimuli_gen.build.builder import BuildSettings


@pytest.mark.slow
def test_small_study_end_to_end(tmp_path):
    protocol = write_small_protocol(tmp_path)
    out = tmp_path / "demo"
    index = run_demo(
        protocol,
        out,
        participants=6,
        seed=3,
        stimuli_kind="build",
        build_settings=BuildSettings(size=96),
    )
    assert index.is_file()
    raw = read_raw_csv(out / "raw.csv")
    assert raw["participant_id"].nunique() == 6 and len(raw) == 6 * 15
    assert sorted(raw.groupby("media")["participant_id"].nunique()) == [3, 3]
    # Perceiving bots answer from the faces: most happy characters are seen as something
    # other than neutral, and most neutral ones as neutral.
    trials = raw[~raw["practice"] & (raw["role"] != "human")]
    happy = trials[trials["emotion"] == "happiness"]["response_expression"]
    calm = trials[trials["emotion"] == "neutral"]["response_expression"]
    assert len(happy) and len(calm)
    assert (happy != "neutral").mean() > 0.5 and (calm == "neutral").mean() > 0.5
    again = tmp_path / "again"
    assert (
        main(["analyze", str(out / "raw.csv"), "--protocol", str(protocol), "--out", str(again)])
        == 0
    )
    demo_json = json.loads((out / "report" / "anova.json").read_text())
    cli_json = json.loads((again / "anova.json").read_text())
    assert demo_json["analyses"] == cli_json["analyses"]
    assert demo_json["descriptives"] == cli_json["descriptives"]
    assert demo_json["input"]["sha256"] == cli_json["input"]["sha256"]


@pytest.mark.slow
def test_a_between_factor_with_another_name(tmp_path):
    """The protocol names the between factor; serve → bots → export → analyze use its name."""
    protocol = write_small_protocol(tmp_path, condition="display")
    out = tmp_path / "demo"
    index = run_demo(protocol, out, participants=6, seed=3, stimuli_kind="cards")
    assert index.is_file()
    header = (out / "raw.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["participant_id", "display", "trial_index"] and "media" not in header
    from emostudy.protocol import load_protocol

    raw = read_raw_csv(out / "raw.csv", load_protocol(protocol))
    assert sorted(raw.groupby("display")["participant_id"].nunique()) == [3, 3]
    data = json.loads((out / "report" / "anova.json").read_text())
    splits = {json.dumps(a["split"]) for a in data["analyses"] if a["split"]}
    assert splits == {'{"display": "video"}', '{"display": "image"}'}
    mixed = next(a for a in data["analyses"] if a["between"] == ["display"])
    assert "display" in {e["effect"] for e in mixed["effects"]}
