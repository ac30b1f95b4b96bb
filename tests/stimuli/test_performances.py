"""Human performances: seeded dynamics, and the RAVDESS-layout folder they are written to."""

from __future__ import annotations

import numpy as np
import pandas as pd

from stimuli_gen.humans.arkit import ARKIT_52, read_livelinkface
from stimuli_gen.humans.performance import INTENSITY, generate, random_expression, random_face
from stimuli_gen.humans.ravdess import PAPER_SELECTION, parse_ravdess_name, scan_ravdess
from stimuli_gen.humans.recordings import write_ravdess

COL = {n: i for i, n in enumerate(ARKIT_52)}


def test_same_seed_same_performance_and_actors_differ():
    a = generate("02", "happiness", "normal", seed=3)
    assert np.array_equal(a.weights, generate("02", "happiness", "normal", seed=3).weights)
    assert not np.array_equal(a.weights, generate("02", "happiness", "normal", seed=4).weights)
    assert not np.array_equal(a.weights, generate("04", "happiness", "normal", seed=3).weights)
    assert a.weights.shape == (105, 52) and a.fps == 30  # 3.5 s at 30 fps
    assert a.weights.min() >= 0 and a.weights.max() <= 1


def test_onset_apex_offset_and_intensity():
    p = generate("01", "happiness", "strong", seed=1)
    smile = p.weights[:, COL["mouthSmileLeft"]]
    assert smile[0] < 0.05 and smile[-1] < 0.2  # starts and ends near rest
    assert smile[p.apex_frame] > 0.8
    normal = generate("01", "happiness", "normal", seed=1)
    assert normal.weights[normal.apex_frame, COL["mouthSmileLeft"]] < smile[p.apex_frame]
    sad = generate("01", "sadness", "normal", seed=1)
    assert sad.weights[sad.apex_frame, COL["mouthFrownLeft"]] > 0.3
    assert sad.weights[:, COL["mouthSmileLeft"]].max() == 0


def test_speech_and_blinks():
    p = generate("03", "neutral", "normal", seed=2)
    jaw = p.weights[:, COL["jawOpen"]]
    peaks = np.flatnonzero((jaw[1:-1] > jaw[:-2]) & (jaw[1:-1] > jaw[2:]) & (jaw[1:-1] > 0.1))
    assert 5 <= len(peaks) <= 8  # ~7 syllables
    assert p.weights[:, COL["eyeBlinkLeft"]].max() > 0.9  # at least one blink
    assert np.abs(p.head).max() < 0.1 and np.abs(np.diff(p.head, axis=0)).max() > 0


def test_ravdess_folder_layout_and_contents(tmp_path):
    out = tmp_path / "ravdess"
    written = write_ravdess(out, actors=["01", "04"], emotions=["neutral", "fear"], size=64)
    # neutral has no strong take: 2 actors x (1 + 2) recordings.
    assert len(written) == 6
    for mp4 in written:
        rec = parse_ravdess_name(mp4)
        assert mp4.parent.name == f"Actor_{rec.actor}"
        assert (rec.modality, rec.channel, rec.statement) == ("video", "speech", 2)
        assert mp4.read_bytes()[4:8] == b"ftyp"
        track = read_livelinkface(mp4.with_suffix(".csv"), fps=30)
        perf = generate(rec.actor, rec.emotion, rec.intensity, rec.repetition)
        assert np.allclose(track.weights, perf.weights, atol=1e-6)
        lm = pd.read_csv(mp4.with_name(mp4.stem + ".landmarks.csv"))
        assert lm.shape == (105, 1 + 68 * 2)
        assert lm.iloc[:, 1:].to_numpy().min() >= 0 and lm.iloc[:, 1:].to_numpy().max() <= 64
    assert parse_ravdess_name(written[0]).sex == "male"
    picked = scan_ravdess(out, **PAPER_SELECTION, extensions=(".mp4",))
    assert [(r.actor, r.emotion) for r in picked] == [
        ("01", "neutral"),
        ("01", "fear"),
        ("04", "neutral"),
        ("04", "fear"),
    ]


def test_a_random_expression_keeps_the_take_and_replaces_its_face():
    from stimuli_gen.characters.catalog import expressions

    units = expressions()["action_units"]
    take = generate("05", "anger", repetition=2)
    faces = [random_expression(np.random.default_rng(s)) for s in range(20)]
    np.testing.assert_array_equal(faces[3], random_expression(np.random.default_rng(3)))
    assert len({tuple(np.flatnonzero(f)) for f in faces}) > 10  # other units each time
    for face in faces:
        moved = set(np.flatnonzero(face))
        assert moved and face.max() <= 1.0
        # only the weights of some of the action units, nothing else
        allowed = {ARKIT_52.index(n) for u in units.values() for n in u}
        assert moved <= allowed
    free = generate("05", "anger", repetition=2, apex=faces[0])
    assert free.apex_frame == take.apex_frame
    np.testing.assert_array_equal(free.head, take.head)
    at = take.apex_frame
    unit = np.flatnonzero(faces[0])[0]
    mouth = {
        ARKIT_52.index(n)
        for n in (
            "jawOpen",
            "mouthFunnel",
            "mouthPucker",
            "mouthStretchLeft",
            "mouthStretchRight",
            "mouthClose",
            "eyeBlinkLeft",
            "eyeBlinkRight",
        )
    }
    if unit not in mouth:  # speech and blinks add to these
        assert np.isclose(free.weights[at, unit], min(1.0, faces[0][unit] * INTENSITY["normal"]))
    np.testing.assert_array_equal(generate("05", "anger", repetition=2).weights, take.weights)


def test_a_random_face_is_seeded_and_often_a_prototype_at_some_strength():
    from stimuli_gen.humans.performance import _prototype

    faces = np.array([random_face(np.random.default_rng(s)) for s in range(300)])
    np.testing.assert_array_equal(faces[7], random_face(np.random.default_rng(7)))
    assert faces.min() >= 0.0 and faces.max() <= 1.0
    assert len({tuple(np.round(f, 6)) for f in faces}) == 300
    looks = {ARKIT_52.index(n) for n in ARKIT_52 if n.startswith(("eyeLook", "eyeBlink"))}
    rest = [i for i in range(52) if i not in looks | {ARKIT_52.index("jawOpen")}]
    # nearly every face moves more than its gaze, lids and jaw (a few draw only those units)
    assert (faces[:, rest].max(axis=1) > 0.02).mean() > 0.95
    assert (faces[:, sorted(looks)].max(axis=1) > 0).all()
    # a prototype alone (p 0.6 × 0.5) points the way the prototype does, at its own strength
    protos = np.array(
        [
            _prototype(e, {})[rest]
            for e in ("anger", "disgust", "fear", "happiness", "sadness", "surprise")
        ]
    )

    def unit(x):  # a face of gaze, lids and jaw alone stays 0
        return x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-12)

    cos = unit(faces[:, rest]) @ unit(protos).T
    alone = cos.max(axis=1) > 1 - 1e-9
    assert 0.2 < alone.mean() < 0.4
    strength = np.linalg.norm(faces[alone][:, rest], axis=1) / np.linalg.norm(
        protos[cos[alone].argmax(axis=1)], axis=1
    )
    assert strength.min() >= 0.15 - 1e-9 and strength.max() <= 1 + 1e-9
    assert strength.min() < 0.35 and strength.max() > 0.8  # weak and strong faces
