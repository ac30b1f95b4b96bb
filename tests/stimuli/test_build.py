"""``stimuli build``: complete for the protocol, the same bytes twice, reused, clear errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from apphelpers import write_small_protocol

from emostudy.manifest import load_manifest, missing_for_protocol
from emostudy.protocol import load_protocol
from stimuli_gen.build.builder import _EXPRESSION, BuildSettings, apex_frame, build_stimuli
from stimuli_gen.humans.performance import generate

ROOT = Path(__file__).resolve().parents[2]
SETTINGS = BuildSettings(size=96)


@pytest.fixture(scope="module")
def small_protocol(tmp_path_factory):
    return load_protocol(write_small_protocol(tmp_path_factory.mktemp("protocol")))


@pytest.fixture(scope="module")
def built(small_protocol, tmp_path_factory):
    root = tmp_path_factory.mktemp("build")
    out, reused = build_stimuli(small_protocol, root / "a", settings=SETTINGS, log=lambda _: None)
    assert not reused
    return root, out


def test_build_is_complete_and_follows_the_contract(built, small_protocol):
    _, out = built
    manifest = load_manifest(out, verify=True)
    assert missing_for_protocol(manifest, small_protocol) == []
    by_kind = {k: [e for e in manifest.stimuli if e.kind == k] for k in ("image", "video")}
    assert len(by_kind["image"]) == len(by_kind["video"]) == 15  # 14 trials + practice
    for e in by_kind["video"]:
        assert e.fps == 24.0 and e.frames == 84 and e.mime == "video/mp4"
    assert {e.method for e in manifest.stimuli} == {
        "human",
        "baseline",
        "interpolation",
        "blendshape",
    }
    assert manifest.inputs_sha256 and len(manifest.inputs_sha256) == 64


def test_methods_give_different_faces_and_stills_are_pngs(built):
    _, out = built
    from PIL import Image

    images = {
        m: np.asarray(Image.open(out / "image" / f"nova-{m}-happiness-a02-image.png"))
        for m in ("baseline", "interpolation", "blendshape")
    }
    assert all(img.shape == (96, 96, 3) for img in images.values())
    assert not np.array_equal(images["baseline"], images["interpolation"])
    assert not np.array_equal(images["baseline"], images["blendshape"])


@pytest.mark.slow
def test_same_inputs_same_bytes_and_reuse(built, small_protocol):
    root, out = built
    performances = root / ".a-performances"
    again, reused = build_stimuli(
        small_protocol, root / "b", performances=performances, settings=SETTINGS, log=lambda _: None
    )
    assert not reused
    files = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(again) for p in again.rglob("*") if p.is_file())
    for f in files:
        assert (out / f).read_bytes() == (again / f).read_bytes(), f
    messages = []
    _, reused = build_stimuli(
        small_protocol, again, performances=performances, settings=SETTINGS, log=messages.append
    )
    assert reused and "reusing" in messages[0]
    # Another input (a changed take) is not reused.
    csv = performances / "Actor_02" / "02-01-03-01-02-01-02.csv"  # a take the trials use
    original = csv.read_text()
    try:
        csv.write_text(original.replace("0.0000000000,", "0.0100000000,", 1))
        _, reused = build_stimuli(
            small_protocol, again, performances=performances, settings=SETTINGS, log=lambda _: None
        )
        assert not reused
    finally:
        csv.write_text(original)


def test_missing_recording_is_named(small_protocol, tmp_path):
    empty = tmp_path / "ravdess"
    (empty / "Actor_02").mkdir(parents=True)
    with pytest.raises(FileNotFoundError, match=r"02-01-01-01-02-01-02\.mp4"):
        build_stimuli(
            small_protocol,
            tmp_path / "out",
            performances=empty,
            settings=SETTINGS,
            log=lambda _: None,
        )
    assert not (tmp_path / "out").exists()


def test_apex_rule_finds_the_expression_peak():
    from stimuli_gen.humans.arkit import BlendshapeTrack

    for emotion in ("happiness", "anger", "surprise"):
        perf = generate("03", emotion)
        w24 = BlendshapeTrack(perf.weights, perf.fps).resample(24).weights
        apex = apex_frame(w24, emotion)
        # The envelope is flat at its peak for a while; the apex lies on that plateau of
        # the expression's shapes, not on a speech or blink peak.
        env = w24[:, _EXPRESSION].sum(1)
        assert env[apex] >= 0.9 * env.max()
        assert abs(apex / 24 - perf.apex_frame / perf.fps) < 2.5
    assert apex_frame(np.zeros((84, 52)), "neutral") == 42
    # A photo held has no apex in time: the middle frame, where a rollout has settled.
    held = np.repeat(generate("03", "anger").weights[[60]], 84, 0)
    assert apex_frame(held, "anger") == 42
    held[10, np.flatnonzero(_EXPRESSION)[0]] += 0.01  # one frame that moves: the peak again
    assert apex_frame(held, "anger") in range(8, 13)


def test_a_bad_recording_is_named_and_nothing_is_written(built, tmp_path, capsys):
    import shutil

    from emostudy.cli import main

    root, _ = built
    protocol_file = write_small_protocol(tmp_path)
    take = "02-01-03-01-02-01-02"
    for suffix, mangle, expect in (
        (".landmarks.csv", lambda t: t.replace(b"\n1,", b"\n1,abc;", 1), "landmarks CSV"),
        (".csv", lambda t: t.replace(b"0.0000000000,", b"abc,", 1), "is not a number"),
        # A video cut short: its first packets only, or the end of its frames missing.
        (".mp4", lambda t: t[:3000], "no video frames"),
        (".mp4", lambda t: t[: len(t) * 6 // 10], "could be decoded"),
    ):
        perf = tmp_path / f"perf{suffix}{len(list(tmp_path.iterdir()))}"
        shutil.copytree(root / ".a-performances", perf)
        f = perf / "Actor_02" / f"{take}{suffix}"
        f.write_bytes(mangle(f.read_bytes()))
        out = tmp_path / f"out{perf.name}"
        assert (
            main(
                [
                    "stimuli",
                    "build",
                    "--protocol",
                    str(protocol_file),
                    "--out",
                    str(out),
                    "--performances",
                    str(perf),
                ]
            )
            == 2
        )
        err = capsys.readouterr().err
        assert str(f) in err and expect in err, err
        assert not out.exists()


def test_stimuli_check_reads_every_stimulus(built, tmp_path, capsys):
    """`stimuli check`: one reading per stimulus (the contract of docs/contracts.md), a
    summary that counts them, and a clear error for a folder that is not a stimulus set."""
    import json
    import shutil

    from emostudy.cli import main
    from emostudy.vocabulary import EMOTIONS

    _, out = built
    assert (
        main(
            [
                "stimuli",
                "check",
                "--stimuli",
                str(out),
                "--workers",
                "1",
                "--json",
                str(tmp_path / "check.json"),
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert "as intended" in printed and "do not read as intended" in printed
    result = json.loads((tmp_path / "check.json").read_text())
    manifest = load_manifest(out)
    assert [r["stimulus_id"] for r in result["stimuli"]] == [e.id for e in manifest.stimuli]
    for r in result["stimuli"]:
        assert set(r) == {
            "stimulus_id",
            "method",
            "character",
            "kind",
            "emotion",
            "answer",
            "probabilities",
        }
        assert list(r["probabilities"]) == list(EMOTIONS)
        assert sum(r["probabilities"].values()) == pytest.approx(1, abs=1e-4)
        assert r["answer"] == max(r["probabilities"], key=r["probabilities"].get)
        assert (r["method"] == "human") == (r["character"] == "human")
    for s in result["summary"]:
        rows = [
            r for r in result["stimuli"] if (r["method"], r["kind"]) == (s["method"], s["kind"])
        ]
        assert s["n"] == len(rows)
        assert s["correct"] == sum(r["answer"] == r["emotion"] for r in rows)
        assert s["neutral"] == sum(r["answer"] == "neutral" for r in rows)
    assert sum(s["n"] for s in result["summary"]) == len(manifest.stimuli)
    # A changed file, or a folder without a manifest: exit 2, the file named, no JSON.
    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    still = next((bad / "image").iterdir())
    still.write_bytes(still.read_bytes()[:-10])
    assert (
        main(["stimuli", "check", "--stimuli", str(bad), "--json", str(tmp_path / "no.json")]) == 2
    )
    assert still.name in capsys.readouterr().err and not (tmp_path / "no.json").exists()
    assert main(["stimuli", "check", "--stimuli", str(tmp_path)]) == 2
    assert "manifest" in capsys.readouterr().err


def test_export_animation_as_csv_and_gltf(built, tmp_path, capsys):
    """Every character stimulus has its curves; the CSV export is them, checked; the glTF
    export is each character once with a clip per stimulus whose jaw follows the curves."""
    import shutil

    from emostudy.cli import main
    from stimuli_gen.build.curves import read_curves
    from stimuli_gen.build.export import animation_channels
    from stimuli_gen.characters.assets_io import character
    from stimuli_gen.characters.gltf import GltfDocument

    _, out = built
    manifest = load_manifest(out)
    mine = [e for e in manifest.stimuli if e.character != "human"]
    assert (
        main(
            [
                "stimuli",
                "export-animation",
                "--stimuli",
                str(out),
                "--out",
                str(tmp_path / "csv"),
                "--format",
                "csv",
            ]
        )
        == 0
    )
    assert sorted(p.stem for p in (tmp_path / "csv").iterdir()) == sorted(e.id for e in mine)
    for e in mine:
        c = read_curves(tmp_path / "csv" / f"{e.id}.csv", e.character)
        assert len(c.frames) == (84 if e.kind == "video" else 1)
        assert c.weights.shape[1] == 52 and c.controls.shape[1] == len(c.controllers)
    assert (
        main(
            ["stimuli", "export-animation", "--stimuli", str(out), "--out", str(tmp_path / "gltf")]
        )
        == 0
    )
    assert sorted(p.name for p in (tmp_path / "gltf").iterdir()) == ["nova.glb", "tess.glb"]
    doc = GltfDocument(tmp_path / "gltf" / "tess.glb")
    clips = {a["name"]: a for a in doc.json["animations"]}
    assert set(clips) == {e.id for e in mine if e.character == "tess"}
    clip = clips["tess-interpolation-happiness-a04-video"]
    nodes = doc.json["nodes"]
    jaw = next(ch for ch in clip["channels"] if nodes[ch["target"]["node"]]["name"] == "jaw")
    times = doc.accessor(clip["samplers"][jaw["sampler"]]["input"])[:, 0]
    quats = doc.accessor(clip["samplers"][jaw["sampler"]]["output"])
    assert len(times) == 84 and times[-1] == pytest.approx(83 / 24)
    c = read_curves(out / "curves" / "tess-interpolation-happiness-a04-video.csv", "tess")
    ch = character("tess")
    want = animation_channels(ch, c.controls)[1]["jaw"]
    assert np.abs(quats - want).max() < 1e-6
    angle = 2 * np.arctan2(np.linalg.norm(quats[:, :3], axis=1), quats[:, 3])
    assert angle.max() > 0.02  # the jaw moves in a happy take
    # A curves file that was changed by hand is named with its row and field.
    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    f = bad / "curves" / "tess-interpolation-happiness-a04-video.csv"
    lines = f.read_text().splitlines()
    fields = lines[3].split(",")
    fields[60] = "lots"
    lines[3] = ",".join(fields)
    f.write_text("\n".join(lines) + "\n")
    capsys.readouterr()
    assert (
        main(["stimuli", "export-animation", "--stimuli", str(bad), "--out", str(tmp_path / "x")])
        == 2
    )
    err = capsys.readouterr().err
    assert str(f) in err and "row 4" in err and "'lots' is not a number" in err
    assert not (tmp_path / "x").exists()


def test_a_held_pose_is_drawn_once_and_shown_again():
    """A clip's frame whose controls repeat the previous frame's is that frame again; a
    change after a hold is drawn."""
    from stimuli_gen.build.builder import _clip_frames
    from stimuli_gen.characters.assets_io import character
    from stimuli_gen.render.renderer import Renderer

    ch = character("nova")
    r = Renderer(64, samples=0)
    x = np.zeros((4, len(ch.rig.names)))
    x[2:, 0] = 0.8
    drawn = []
    real = ch.render
    ch.render = lambda *a, **k: drawn.append(1) or real(*a, **k)
    try:
        frames = [f.copy() for f in _clip_frames(ch, r, x, 64)]
    finally:
        del ch.render
    assert len(drawn) == 2
    assert np.array_equal(frames[0], frames[1]) and np.array_equal(frames[2], frames[3])
    assert not np.array_equal(frames[1], frames[2])
    assert all(
        np.array_equal(f, ch.render(r, c, layout="i420")) for f, c in zip(frames, x, strict=True)
    )
