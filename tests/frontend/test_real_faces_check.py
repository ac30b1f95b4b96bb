"""scripts/real_faces_check.py: the real-face input sets as RAVDESS folders, their protocols,
and the per-method count (the build and check themselves are the CLI's, tested elsewhere)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from realfaces import FEAT_WHEEL, feat_file

from emostudy.protocol import load_protocol
from stimuli_gen.humans.ravdess import parse_ravdess_name
from stimuli_gen.render.video import read_frames

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location(
    "real_faces_check", ROOT / "scripts" / "real_faces_check.py"
)
rfc = importlib.util.module_from_spec(spec)
spec.loader.exec_module(rfc)


def test_each_set_is_a_protocol_and_a_ravdess_folder_of_every_actor(tmp_path):
    feat_file(rfc.PHOTOS["anger"])  # skips (fails in CI) without the wheel
    assert rfc.WHEEL == FEAT_WHEEL
    for name, emotions in rfc.SETS.items():
        path = rfc.write_protocol(emotions, name, tmp_path / f"{name}.yaml")
        protocol = load_protocol(path)
        assert list(protocol.factors["emotion"].levels) == emotions
        actors = rfc._actors(path)
        assert actors == ["01", "02", "03", "04", "06"]
        folder = rfc.lay_out(name, FEAT_WHEEL, tmp_path / name, actors)
        for a in actors:
            files = sorted((folder / f"Actor_{a}").iterdir())
            assert sorted(parse_ravdess_name(f.name).emotion for f in files) == sorted(emotions)
            assert {parse_ravdess_name(f.name).actor for f in files} == {a}
    parts = {
        parse_ravdess_name(f.name).emotion: f for f in (tmp_path / "video" / "Actor_02").iterdir()
    }
    # 0-5.5 s and 10 s to the end of a 472-frame clip at 23.98 fps
    assert len(read_frames(parts["sadness"])[0]) == 132
    assert len(read_frames(parts["happiness"])[0]) == 472 - 240
    grace = next((tmp_path / "photos" / "Actor_01").glob("02-01-01-*"))
    assert grace.suffix == ".jpg" and grace.stat().st_size > 10_000


def test_the_captures_set_is_each_take_capture_like_and_the_seed_says_which_draw(tmp_path):
    from stimuli_gen.humans.arkit import ARKIT_52, read_livelinkface
    from stimuli_gen.humans.performance import generate

    first = rfc.lay_out_captures(tmp_path / "a", ["02", "03"])
    again = rfc.lay_out_captures(tmp_path / "b", ["02"])
    other = rfc.lay_out_captures(tmp_path / "c", ["02"], seed=8)
    name = next(
        f.name
        for f in (first / "Actor_02").iterdir()
        if parse_ravdess_name(f.name).emotion == "sadness"
    )
    assert (first / "Actor_02" / name).read_bytes() == (again / "Actor_02" / name).read_bytes()
    take = generate("02", "sadness")
    read = {
        d: read_livelinkface(d / "Actor_02" / name, fps=take.fps).weights for d in (first, other)
    }
    clean = take.weights
    assert read[first].shape == clean.shape
    # Another person's capture of the same take: a resting level where the take is at rest,
    # and the expression still there (browInnerUp, sadness's strongest weight, rises).
    assert (read[first][:5] > clean[:5] + 0.02).sum() >= 10
    brow = ARKIT_52.index("browInnerUp")
    assert read[first][:, brow].max() - read[first][:5, brow].mean() > 0.2
    assert abs(read[first] - read[other]).mean() > 0.01  # another draw
    three = sorted(f.name for f in (first / "Actor_03").iterdir())
    assert sorted(parse_ravdess_name(n).emotion for n in three) == sorted(rfc.EMOTIONS)


def test_the_count_leaves_out_the_human_and_the_practice_stimuli():
    def row(sid, method, emotion, answer):
        return {"stimulus_id": sid, "method": method, "emotion": emotion, "answer": answer}

    check = {
        "stimuli": [
            row("human-human-anger-a02-image", "human", "anger", "anger"),
            row("nova-blendshape-happiness-a06-image", "blendshape", "happiness", "neutral"),
            row("nova-blendshape-anger-a02-image", "blendshape", "anger", "neutral"),
            row("nova-blendshape-neutral-a02-image", "blendshape", "neutral", "neutral"),
            row("nova-baseline-anger-a02-image", "baseline", "anger", "anger"),
        ]
    }
    out = rfc.summary(check, "nova-blendshape-happiness-a06-")
    assert set(out) == {"blendshape", "baseline"}
    assert out["blendshape"] == {"n": 2, "right": 1, "neutral": 1}
    assert out["baseline"]["right"] == 1 and out["baseline"]["neutral"] == 0


def test_the_teachers_mean_leaves_out_the_held_out_actor_and_reaches_every_character():
    import numpy as np

    from stimuli_gen.characters.assets_io import character
    from stimuli_gen.training.steps.run import PRIMARY
    from stimuli_gen.training.train import TrainConfig

    rig, poses = character(PRIMARY).rig, character(PRIMARY).key_poses
    actors = list(TrainConfig().hevd_actors)
    teacher = np.tile(rig.vector(poses["happiness"]), (len(actors), 1))
    teacher[-1] = np.nan  # the held-out actor: a mean with it is NaN
    readings = [
        {
            "emotion": "happiness",
            "actors": actors,
            "teacher": teacher,
            "network": rig.vector(poses["surprise"]),
        }
    ]
    rows = rfc.teacher_mean_probe(readings, None)
    assert [r[1] for r in rows] == ["nova", "tess", "bruno", "kip"]
    assert all(r[0] == "happiness" and r[2] == "happiness" and r[3] == "surprise" for r in rows), (
        rows
    )
    (row,) = rfc.teacher_probe(readings, None, actors=("05",))
    assert row[:3] == ("happiness", "05", "happiness") and row[4] == "surprise"


def test_the_geometry_of_the_video_puts_her_crying_mouth_nearer_a_smile_than_our_sadness(tmp_path):
    feat_file(rfc.VIDEO)
    geo = rfc.video_geometry(FEAT_WHEEL, tmp_path)
    width, lips = 0, [7, 8]  # features.FEATURE_NAMES
    happy, sad = geo["directions"]["happiness"], geo["directions"]["sadness"]
    assert happy[width] > 0.1 and min(happy[lips]) > 0.05
    assert sad[width] < 0 and max(sad[lips]) < 0
    parts = geo["parts"]
    assert [parts[p]["frames"] for p in ("crying", "laugh")] == [132, 232]
    # Against a neutral face, her crying widens the mouth and does not lower its corners,
    # as a smile and unlike our sadness; the front end reads a smile there.
    cry, laugh = parts["crying"], parts["laugh"]
    assert cry["change"][width] > 0.05 and min(cry["change"][lips]) > max(sad[lips])
    assert cry["cosine"]["happiness"] > cry["cosine"]["sadness"]
    assert laugh["change"][width] > 0.1 and min(laugh["change"][lips]) > 0.03
    assert cry["weights"]["mouthSmileLeft"] > 0.4
