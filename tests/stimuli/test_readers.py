"""Blendshape readers on the real fixture files and on malformed ones; RAVDESS names."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SHARED, _need

from stimuli_gen.humans.arkit import (
    ARKIT_52,
    BlendshapeFileError,
    canonical_name,
    read_blendshape_csv,
    read_blendshapes,
    read_livelinkface,
    read_mediapipe_pbtxt,
)
from stimuli_gen.humans.ravdess import (
    PAPER_SELECTION,
    RavdessNameError,
    parse_ravdess_name,
    ravdess_name,
    scan_ravdess,
)

FIX = SHARED / "fixtures"
LLF = FIX / "livelinkface" / "MySlate_3_Jason_Millers_iPhone.csv"
MP = FIX / "mediapipe" / "portrait_expected_blendshapes.pbtxt"


def test_arkit_names_match_live_link_face_and_mediapipe():
    header = _need(LLF).read_text().splitlines()[0].split(",")
    assert sorted(canonical_name(h) for h in header[2:54]) == sorted(ARKIT_52)
    assert len(set(ARKIT_52)) == 52
    labels = [line.split('"')[1] for line in _need(MP).read_text().splitlines() if "label:" in line]
    assert set(labels) - {"_neutral"} == set(ARKIT_52) - {"tongueOut"}


def test_live_link_face_fixture_resampled():
    track = read_livelinkface(_need(LLF), fps=30)
    # 328 frames at 60 fps = 5.45 s -> 164 frames at 30 fps.
    assert track.fps == 30 and track.weights.shape == (164, 52)
    raw = np.loadtxt(LLF, delimiter=",", skiprows=1, usecols=range(2, 54))
    header = LLF.read_text().splitlines()[0].split(",")[2:54]
    j = header.index("JawOpen")
    # Every other 60 fps frame lies on the 30 fps grid (to the timecode's ms rounding).
    assert np.allclose(track.column("jawOpen")[:50], raw[:100:2, j], atol=2e-3)
    same_rate = read_livelinkface(LLF, fps=60)
    assert same_rate.n_frames in (327, 328)


def test_live_link_face_variant_header(tmp_path):
    text = _need(LLF).read_text().replace("BlendShapeCount", "BlendshapeCount", 1)
    alt = tmp_path / "alt.csv"
    alt.write_text(text)
    assert np.array_equal(read_livelinkface(alt).weights, read_livelinkface(LLF).weights)
    assert read_blendshapes(alt).weights.shape == (164, 52)


def test_mediapipe_smile():
    track = read_mediapipe_pbtxt(_need(MP))
    assert track.weights.shape == (1, 52)
    assert track.column("mouthSmileLeft")[0] > 0.5 and track.column("tongueOut")[0] == 0
    assert read_blendshapes(MP).weights.shape == (1, 52)


def _plain(tmp_path, rows, header=None):
    header = header or list(ARKIT_52)
    path = tmp_path / "w.csv"
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(map(str, r)) for r in rows) + "\n")
    return path


def test_plain_csv_any_case_and_time_column(tmp_path):
    pascal = [n[0].upper() + n[1:] for n in ARKIT_52]
    path = _plain(tmp_path, [[0.1] * 52, [0.3] * 52], header=pascal)
    assert read_blendshape_csv(path).weights.shape == (2, 52)
    timed = _plain(tmp_path, [[0.0] + [0.0] * 52, [1.0] + [1.0] * 52], header=["time", *ARKIT_52])
    track = read_blendshape_csv(timed, fps=10)
    assert track.n_frames == 11 and track.weights[5, 0] == pytest.approx(0.5)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda h, r: (h[:-2], [x[:-2] for x in r]), "missing column(s) ['noseSneerRight']"),
        (lambda h, r: (h + ["smirk"], [x + [0] for x in r]), "unknown column(s) ['smirk']"),
        (lambda h, r: (h, [r[0], ["nan"] * 52]), "row 3: column 'eyeBlinkLeft': is not a number"),
        (
            lambda h, r: (h, [r[0], [0.2] * 51 + [1.5]]),
            "row 3: column 'tongueOut': 1.5 is outside [0, 1]",
        ),
        (lambda h, r: (h, [r[0], [0.2] * 51]), "row 3: has 51 fields"),
        (
            lambda h, r: (h, [r[0], ["x"] + [0.2] * 51]),
            "row 3: column 'eyeBlinkLeft': 'x' is not a number",
        ),
    ],
)
def test_plain_csv_errors_name_file_row_and_column(tmp_path, edit, message):
    header, rows = edit(list(ARKIT_52), [[0.1] * 52, [0.2] * 52])
    path = _plain(tmp_path, rows, header=header)
    with pytest.raises(BlendshapeFileError) as err:
        read_blendshape_csv(path)
    assert str(path) in str(err.value) and message in str(err.value)


def test_live_link_face_errors(tmp_path):
    lines = _need(LLF).read_text().splitlines()
    bad_tc = tmp_path / "tc.csv"
    bad_tc.write_text("\n".join([lines[0], lines[1], "00:32:xx:07.867" + lines[2][15:]]))
    with pytest.raises(BlendshapeFileError, match=r"row 3: column 'Timecode'"):
        read_livelinkface(bad_tc)
    back = tmp_path / "back.csv"
    back.write_text("\n".join([lines[0], lines[2], lines[1]]))
    with pytest.raises(BlendshapeFileError, match="does not increase"):
        read_livelinkface(back)
    with pytest.raises(BlendshapeFileError, match="not a Live Link Face CSV"):
        read_livelinkface(_plain(tmp_path, [[0.1] * 52]))
    with pytest.raises(BlendshapeFileError, match="no such file"):
        read_livelinkface(tmp_path / "nope.csv")


# Real RAVDESS names (from the corpus' documentation and file listings).
REAL_NAMES = {
    "02-01-06-01-02-01-12.mp4": ("video", "speech", "fear", "normal", 2, 1, "12", "female"),
    "01-01-01-01-01-01-01.mp4": ("audio-video", "speech", "neutral", "normal", 1, 1, "01", "male"),
    "03-01-05-02-02-02-03.wav": ("audio", "speech", "anger", "strong", 2, 2, "03", "male"),
    "02-02-03-02-01-01-24.mp4": ("video", "song", "happiness", "strong", 1, 1, "24", "female"),
    "01-01-08-02-02-01-17.mp4": ("audio-video", "speech", "surprise", "strong", 2, 1, "17", "male"),
    "03-01-02-01-01-02-08.wav": ("audio", "speech", "calm", "normal", 1, 2, "08", "female"),
}


@pytest.mark.parametrize("name", sorted(REAL_NAMES))
def test_real_ravdess_names_parse_and_round_trip(name):
    r = parse_ravdess_name(name)
    assert (
        r.modality,
        r.channel,
        r.emotion,
        r.intensity,
        r.statement,
        r.repetition,
        r.actor,
        r.sex,
    ) == REAL_NAMES[name]
    assert r.stem + name[-4:] == name


@pytest.mark.parametrize(
    "name, why",
    [
        ("02-01-06-01-02-01.mp4", "not a RAVDESS name"),
        ("04-01-06-01-02-01-12.mp4", "modality code 04"),
        ("02-01-09-01-02-01-12.mp4", "emotion code 09"),
        ("02-01-01-02-02-01-12.mp4", "no strong-intensity neutral"),
        ("02-01-06-01-02-01-00.mp4", "actor 00"),
        ("02-02-07-01-02-01-12.mp4", "song has no disgust"),
    ],
)
def test_bad_ravdess_names(name, why):
    with pytest.raises(RavdessNameError, match=why):
        parse_ravdess_name(name)


def test_a_labs_own_actors_go_past_24(tmp_path):
    # RAVDESS stops at 24; a lab's folder in its layout need not (issue 46: Actor_31).
    stem = ravdess_name("video", "speech", "anger", "normal", 2, 1, "31")
    assert stem == "02-01-05-01-02-01-31"
    (tmp_path / "Actor_31").mkdir()
    (tmp_path / "Actor_31" / f"{stem}.mp4").write_bytes(b"")
    assert [r.actor for r in scan_ravdess(tmp_path)] == ["31"]
    with pytest.raises(RavdessNameError, match="01..99"):
        ravdess_name("video", "speech", "anger", "normal", 2, 1, "100")


def test_scanner_selects_as_the_paper(tmp_path):
    for actor in ("01", "02", "03", "04"):
        folder = tmp_path / f"Actor_{actor}"
        folder.mkdir()
        for emo in ("neutral", "anger", "happiness"):
            for inten in ("normal", "strong"):
                if emo == "neutral" and inten == "strong":
                    continue
                for mod in ("video", "audio-video"):
                    for st in (1, 2):
                        stem = ravdess_name(mod, "speech", emo, inten, st, 1, actor)
                        (folder / f"{stem}.mp4").write_bytes(b"")
        (folder / "notes.txt").write_text("not a recording")
    picked = scan_ravdess(tmp_path, **PAPER_SELECTION, actors=["01", "02"])
    # In RAVDESS code order: 01 neutral, 03 happy, 05 angry.
    assert [(r.actor, r.emotion) for r in picked] == [
        ("01", "neutral"),
        ("01", "happiness"),
        ("01", "anger"),
        ("02", "neutral"),
        ("02", "happiness"),
        ("02", "anger"),
    ]
    assert all(
        r.modality == "video" and r.statement == 2 and r.intensity == "normal" for r in picked
    )
    (tmp_path / "Actor_01" / "02-01-05-01-02-01-02.mp4").write_bytes(b"")
    with pytest.raises(RavdessNameError, match="inside Actor_01"):
        scan_ravdess(tmp_path)


def _mediapipe_csv(tmp_path, frames: int = 3):
    """A MediaPipe blendshape CSV as users export it from FaceLandmarker's output: a
    timestamp, `_neutral` first, the 51 names in MediaPipe's (alphabetical) order, no
    tongueOut; the scores are the fixture portrait's."""
    import re

    text = _need(MP).read_text()
    pairs = re.findall(r'score:\s*([-+0-9.eE]+)\s*label:\s*"([^"]+)"', text)
    names = [label for _, label in pairs]
    scores = [float(s) for s, _ in pairs]
    rows = [
        [f"{1000 * k / 30:.3f}"] + [f"{min(1.0, s * (1 + 0.1 * k)):.6f}" for s in scores]
        for k in range(frames)
    ]
    path = tmp_path / "mediapipe.csv"
    path.write_text(
        ",".join(["timestamp_ms", *names]) + "\n" + "\n".join(",".join(r) for r in rows) + "\n"
    )
    return path, names, scores


def test_a_mediapipe_csv_as_users_export_it(tmp_path):
    path, names, scores = _mediapipe_csv(tmp_path)
    assert names[0] == "_neutral" and "tongueOut" not in names and len(names) == 52
    track = read_blendshapes(path, fps=30.0)
    assert track.filled == ("tongueOut",) and (track.column("tongueOut") == 0).all()
    first = dict(zip(names, scores, strict=True))
    assert track.weights[0, ARKIT_52.index("mouthSmileLeft")] == pytest.approx(
        first["mouthSmileLeft"], abs=1e-6
    )
    assert track.n_frames == 3  # 0, 33.3, 66.7 ms at 30 fps
    # The same frame as the pbtxt gives.
    np.testing.assert_allclose(track.weights[0], read_mediapipe_pbtxt(MP).weights[0], atol=1e-6)
    bad = tmp_path / "bad.csv"
    bad.write_text(path.read_text().replace("\n33.333,", "\n0.000,", 1))
    with pytest.raises(
        BlendshapeFileError,
        match=r"bad.csv:row 3: column 'timestamp_ms' "
        "does not increase",
    ):
        read_blendshapes(bad)


def test_per_frame_arrays_with_a_names_file(tmp_path):
    import json

    names = ["_neutral", *[n for n in ARKIT_52 if n != "tongueOut"]]
    values = np.random.default_rng(0).random((5, len(names)))
    np.save(tmp_path / "take.npy", values)
    (tmp_path / "take.names.json").write_text(json.dumps(names))
    track = read_blendshapes(tmp_path / "take.npy", fps=24.0)
    assert track.weights.shape == (5, 52) and track.fps == 24.0
    assert track.filled == ("tongueOut",)
    np.testing.assert_array_equal(track.column("jawOpen"), values[:, names.index("jawOpen")])
    (tmp_path / "take.names.json").unlink()
    (tmp_path / "take.names.txt").write_text("\n".join(names) + "\n")
    assert np.array_equal(read_blendshapes(tmp_path / "take.npy").weights, track.weights)
    doc = {"names": list(ARKIT_52), "weights": [[0.5] * 52, [0.25] * 52], "fps": 60}
    (tmp_path / "take.json").write_text(json.dumps(doc))
    as_json = read_blendshapes(tmp_path / "take.json")
    assert as_json.fps == 60 and as_json.filled == () and as_json.weights[1, 0] == 0.25


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda d: np.save(d / "x.npy", np.zeros((3, 52))), "no names file beside it"),
        (
            lambda d: (
                np.save(d / "x.npy", np.zeros((3, 51))),
                (d / "x.names.txt").write_text("\n".join(ARKIT_52)),
            ),
            r"expected frames × 52 values .* got shape \(3, 51\)",
        ),
        (
            lambda d: (
                np.save(d / "x.npy", np.full((2, 52), 1.5)),
                (d / "x.names.txt").write_text("\n".join(ARKIT_52)),
            ),
            "row 0: column 'eyeBlinkLeft': 1.5 is outside",
        ),
        (
            lambda d: (
                np.save(d / "x.npy", np.zeros((2, 52))),
                (d / "x.names.txt").write_text("\n".join(["smile", *ARKIT_52[1:]])),
            ),
            r"unknown column\(s\) \['smile'\]",
        ),
        (
            lambda d: (d / "x.json").write_text('{"names": ["jawOpen"], "weights": [[0.1, 0.2]]}'),
            "weights row 0: needs 1 numbers",
        ),
        (lambda d: (d / "x.json").write_text("[1, 2"), "not JSON"),
        (lambda d: (d / "x.npy").write_bytes(b"not numpy"), "no names file|not a .npy"),
    ],
)
def test_malformed_arrays_are_named(tmp_path, make, message):
    make(tmp_path)
    path = tmp_path / ("x.json" if (tmp_path / "x.json").exists() else "x.npy")
    with pytest.raises(BlendshapeFileError, match=message) as err:
        read_blendshapes(path)
    assert path.name in str(err.value)


def test_build_input_reports_a_filled_shape(tmp_path):
    """`stimuli build --input` reads a MediaPipe CSV before its workers start: the missing
    tongueOut is reported, a malformed file stops the build with its name."""
    from stimuli_gen.build.builder import _check_blendshape_inputs

    path, _, _ = _mediapipe_csv(tmp_path)
    said = []
    _check_blendshape_inputs([path], said.append)
    assert said == ["mediapipe.csv: no tongueOut; filled with 0"]
    path.write_text("_neutral,jawOpen\n0.1,0.2\n")
    with pytest.raises(BlendshapeFileError, match="mediapipe.csv: missing column"):
        _check_blendshape_inputs([path], said.append)
