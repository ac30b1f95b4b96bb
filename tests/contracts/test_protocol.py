from __future__ import annotations

from pathlib import Path

import pytest

from emostudy.protocol import ProtocolError, load_protocol, parse_protocol

ROOT = Path(__file__).resolve().parents[2]


def test_mm23_is_the_papers_study(mm23):
    assert mm23.id == "mm23"
    for media in ("video", "image"):
        trials = mm23.trials(media)
        assert len(trials) == 91
        roles = [t.role for t in trials]
        assert roles.count("human") == 7 and roles.count("primary") == 21
        assert roles.count("secondary") == 63
        assert len({t.stimulus_id for t in trials}) == 91
        assert all(t.kind == media for t in trials)
    assert mm23.levels("emotion") == (
        "neutral",
        "anger",
        "sadness",
        "fear",
        "disgust",
        "happiness",
        "surprise",
    )
    assert [q.id for q in mm23.questions] == ["response_expression", "intensity", "appeal"]
    assert mm23.question("intensity").anchors[1]["en"] == "Not at all"
    assert mm23.analysis.anovas[0].within == ("method", "character", "emotion")
    assert mm23.practice_trial("video").stimulus_id not in {
        t.stimulus_id for t in mm23.trials("video")
    }


def mutated(old: str, new: str) -> str:
    text = (ROOT / "protocols" / "mm23.yaml").read_text(encoding="utf-8")
    assert old in text
    return text.replace(old, new, 1)


@pytest.mark.parametrize(
    "old, new, message",
    [
        ("levels: [video, image]", "levels: [video, audio]", r"mm23\.yaml:\d+: .*media"),
        (
            "within: [method, character, emotion]\n",
            "within: [method, charcter, emotion]\n",
            r"unknown factor 'charcter'",
        ),
        ("expected_trials: 91", "expected_trials: 90", r"the trial sets give 91 trials"),
        (
            "    min: 1\n",
            "    min: one\n",
            r"mm23\.yaml:\d+: questions\.1\.min: Input should be a valid integer",
        ),
        (
            'version: "1.0.0"\n',
            'version: "1.0.0"\nextra_key: 1\n',
            r"mm23\.yaml:\d+: extra_key: Extra inputs are not permitted",
        ),
        ("{id: tess, role: secondary", "{id: tess, role: primary", r"exactly one character"),
    ],
)
def test_bad_protocol_names_key_and_line(old, new, message):
    with pytest.raises(ProtocolError, match=message):
        parse_protocol(mutated(old, new), source="mm23.yaml")


def test_error_line_points_at_the_key():
    text = mutated("    min: 1\n", "    min: one\n")
    line = next(i for i, s in enumerate(text.splitlines(), 1) if "min: one" in s)
    with pytest.raises(ProtocolError, match=rf"mm23\.yaml:{line}: "):
        parse_protocol(text, source="mm23.yaml")


def test_unreadable_protocols(tmp_path):
    with pytest.raises(ProtocolError, match="nope.yaml: no such file"):
        load_protocol(tmp_path / "nope.yaml")
    (tmp_path / "bad.yaml").write_text("id: [unclosed\n")
    with pytest.raises(ProtocolError, match=r"bad\.yaml:\d+: not valid YAML"):
        load_protocol(tmp_path / "bad.yaml")
    (tmp_path / "list.yaml").write_text("- 1\n")
    with pytest.raises(ProtocolError, match="mapping at the top level"):
        load_protocol(tmp_path / "list.yaml")
