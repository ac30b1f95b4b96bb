"""The stimulus manifest contract: tests build small fixture stimuli of their own."""

from __future__ import annotations

import json

import pytest

from emostudy.manifest import (
    ManifestError,
    load_manifest,
    missing_for_protocol,
    stimulus_id,
    write_manifest,
)


def fixture_stimuli(folder, trials):
    entries = []
    for t in trials:
        rel = f"{t.kind}/{t.stimulus_id}.{'mp4' if t.kind == 'video' else 'png'}"
        (folder / rel).parent.mkdir(parents=True, exist_ok=True)
        (folder / rel).write_bytes(f"fixture {t.stimulus_id}".encode())
        entry = dict(
            id=t.stimulus_id,
            kind=t.kind,
            role=t.role,
            character=t.character,
            method=t.method,
            emotion=t.emotion,
            actor=t.actor,
            path=rel,
            mime="video/mp4" if t.kind == "video" else "image/png",
            width=64,
            height=64,
        )
        if t.kind == "video":
            entry.update(fps=24.0, frames=84)
        entries.append(entry)
    return entries


def test_write_then_load_covers_protocol(tmp_path, mm23):
    trials = [
        *mm23.trials("video"),
        mm23.practice_trial("video"),
        *mm23.trials("image"),
        mm23.practice_trial("image"),
    ]
    write_manifest(
        tmp_path, fixture_stimuli(tmp_path, trials), {"name": "test", "version": "0", "seed": 1}
    )
    m = load_manifest(tmp_path)
    assert len(m.stimuli) == 184
    assert missing_for_protocol(m, mm23) == []
    assert m.by_id()[stimulus_id("nova", "blendshape", "anger", "video", "02")].fps == 24.0


def test_missing_and_tampered(tmp_path, mm23):
    with pytest.raises(ManifestError, match="no stimulus manifest; build one with"):
        load_manifest(tmp_path)
    trials = mm23.trials("video")[:3]
    write_manifest(
        tmp_path, fixture_stimuli(tmp_path, trials), {"name": "test", "version": "0", "seed": 1}
    )
    assert len(missing_for_protocol(load_manifest(tmp_path), mm23)) == 2 * 92 - 3
    (tmp_path / trials[0].kind / f"{trials[0].stimulus_id}.mp4").write_bytes(b"changed")
    with pytest.raises(ManifestError, match="does not match its size/sha256"):
        load_manifest(tmp_path)


@pytest.mark.parametrize(
    "change, message",
    [
        ({"path": "../etc/passwd"}, "path must be relative inside the folder"),
        ({"id": "whatever"}, "id must be"),
        ({"frames": None}, "a video entry needs fps and frames"),
        ({"method": "faceware"}, "method"),
    ],
)
def test_invalid_entries(tmp_path, mm23, change, message):
    entries = fixture_stimuli(tmp_path, mm23.trials("video")[:1])
    write_manifest(tmp_path, entries, {"name": "t", "version": "0", "seed": 1})
    raw = json.loads((tmp_path / "manifest.json").read_text())
    raw["stimuli"][0].update(change)
    (tmp_path / "manifest.json").write_text(json.dumps(raw))
    with pytest.raises(ManifestError, match=message):
        load_manifest(tmp_path)
