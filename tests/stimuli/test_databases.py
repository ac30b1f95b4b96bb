"""CED-3D and CED-2D: labelled, seeded, inside the rig's ranges, and they carry expression."""

from __future__ import annotations

import numpy as np

from emostudy.protocol import EMOTIONS
from stimuli_gen.characters.assets_io import character
from stimuli_gen.methods.features import FEATURE_NAMES
from stimuli_gen.training.databases import ExpressionDB, ced2d, ced3d


def test_ced3d_is_seeded_balanced_and_in_range():
    ch = character("tess")
    db = ced3d(ch, n=700, seed=1)
    assert db.controls.shape == (700, len(ch.rig.names))
    assert np.bincount(db.labels).tolist() == [100] * 7
    assert np.all(db.controls >= ch.rig.lower) and np.all(db.controls <= ch.rig.upper)
    assert np.array_equal(db.controls, ced3d(ch, n=700, seed=1).controls)
    assert not np.array_equal(db.controls, ced3d(ch, n=700, seed=2).controls)
    anger = db.controls[db.labels == EMOTIONS.index("anger")]
    assert np.std(anger, axis=0).max() > 0.05  # variation around the pose


def test_ced2d_landmarks_and_features_tell_emotions_apart(tmp_path):
    ch = character("kip")
    db = ced2d(ced3d(ch, n=140, seed=3), ch)
    assert db.landmarks.shape == (140, 68, 2) and db.features.shape == (140, 9)
    f = {e: db.features[db.labels == i].mean(0) for i, e in enumerate(EMOTIONS)}
    col = {n: i for i, n in enumerate(FEATURE_NAMES)}
    assert f["surprise"][col["closed_mouth_height"]] > f["neutral"][col["closed_mouth_height"]]
    assert f["happiness"][col["right_lip_height"]] > f["sadness"][col["right_lip_height"]]
    assert f["surprise"][col["left_brow_height"]] > f["anger"][col["left_brow_height"]]
    back = ExpressionDB.load(db.save(tmp_path / "kip.npz"))
    assert np.array_equal(back.features, db.features) and back.character == "kip"


def test_hed_stills_speak_as_the_takes_do():
    """A HED still's speech is a frame of the takes' sentence (the same vowel shapes), so
    the human-face classifier learns that a spoken "i" is not a smile: some neutral stills
    have the lips spread by speech alone, some rounded, and none more than a take does."""
    from stimuli_gen.humans.arkit import ARKIT_52
    from stimuli_gen.humans.identities import hed_samples
    from stimuli_gen.humans.performance import generate

    idx = {n: i for i, n in enumerate(ARKIT_52)}
    hed = hed_samples(200, seed=3)
    neutral = hed.weights[hed.labels == EMOTIONS.index("neutral")]
    take = np.max([generate(a, "neutral", seed=3).weights for a in ("05", "06")], axis=(0, 1))
    for name in ("mouthStretchLeft", "mouthFunnel", "jawOpen"):
        w = neutral[:, idx[name]]
        assert np.mean(w > 0.1) > 0.1, name
        assert w.max() <= take[idx[name]] + 0.1, name
