"""Real-capture statistics (what a person's ARKit track looks like) and the capture-like
CBD drawn from them (issue 14)."""

from __future__ import annotations

import numpy as np
import pytest

from stimuli_gen.humans.arkit import ARKIT_52
from stimuli_gen.humans.capture import (
    ACTIVE,
    PAIRS,
    REGIONS,
    load_stats,
    measure,
    mixed,
    realistic,
)
from stimuli_gen.training.mlp import MLP
from stimuli_gen.training.mlp_onnx import rollout_graph
from stimuli_gen.training.steps.blendshape_net import history_rows, rollout, smooth_targets

IDX = {n: k for k, n in enumerate(ARKIT_52)}


def _track(t: int, seed: int, rest: float = 0.0, noise: float = 0.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    w = np.full((t, 52), rest)
    w[:, IDX["mouthSmileLeft"]] += 0.5 * (1 - np.cos(np.linspace(0, 2 * np.pi, t))) / 2
    w[:, IDX["mouthSmileRight"]] = w[:, IDX["mouthSmileLeft"]]
    return np.clip(w + rng.normal(0, noise, w.shape), 0, 1)


def test_measure_finds_what_was_put_in():
    fps = 24.0
    tracks = {"a": _track(240, 0, rest=0.2, noise=0.02), "b": _track(240, 1, rest=0.2, noise=0.02)}
    for w in tracks.values():  # two blinks in each 10 s track
        for at in (50, 170):
            w[at : at + 3, [IDX["eyeBlinkLeft"], IDX["eyeBlinkRight"]]] = 0.9
    s = measure(tracks, fps)
    assert s.sources == ["a", "b"]
    assert abs(s.rest_mean[IDX["browInnerUp"]] - 0.2) < 0.03
    assert 0.012 < s.noise_sd[IDX["browInnerUp"]] < 0.03
    assert s.blinks_per_s == pytest.approx(4 / 20, abs=1e-9)
    assert s.asymmetry_sd < 0.1  # the smile is symmetric
    assert s.speech_jaw_sd == 0.0  # no track was named as speech
    with pytest.raises(ValueError, match="bad: need T × 52"):
        measure({"bad": np.zeros((10, 51))}, fps)
    with pytest.raises(ValueError, match="no capture tracks"):
        measure({}, fps)


def test_the_committed_statistics_come_from_real_captures():
    s = load_stats()
    assert "MySlate_3_Jason_Millers_iPhone.csv" in s.sources
    assert "WolfgangLanger_Pexels.mp4" in s.sources
    assert len(s.rest_mean) == len(s.rest_sd) == len(s.noise_sd) == 52
    # Real faces at rest squint a little (MediaPipe and ARKit alike): not zero.
    assert s.rest_mean[IDX["eyeSquintLeft"]] > 0.05
    assert 0 < s.log_gain_sd < 1 and 0 < s.asymmetry_sd < 1 and s.blinks_per_s > 0


def test_capture_like_versions_keep_the_expression_and_are_seeded():
    s = load_stats()
    clean = _track(84, 0)
    a = realistic(clean, 24.0, np.random.default_rng(5), s)
    b = realistic(clean, 24.0, np.random.default_rng(5), s)
    c = realistic(clean, 24.0, np.random.default_rng(6), s)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert a.shape == clean.shape and a.min() >= 0 and a.max() <= 1
    # A resting level shows where the clean track is 0; the smile still rises and falls.
    assert a[:, IDX["eyeSquintLeft"]].mean() > 0.02
    smile = a[:, IDX["mouthSmileLeft"]]
    assert smile[40:44].mean() > smile[:4].mean() + 0.2
    # Each pair gets its own gain per side.
    draws = np.stack([realistic(clean, 24.0, np.random.default_rng(k), s) for k in range(20)])
    a_, b_ = PAIRS[[p[0] for p in PAIRS].index(IDX["mouthSmileLeft"])]
    assert np.abs(draws[:, 40, a_] - draws[:, 40, b_]).max() > 0.02


def _moving(w: np.ndarray, span: float = ACTIVE) -> set[int]:
    spans = np.percentile(w, 95, axis=0) - np.percentile(w, 10, axis=0)
    return set(np.flatnonzero(spans > span).tolist())


def test_capture_like_versions_move_idle_weights_along_with_the_take():
    s = load_stats()
    clean = _track(84, 0)
    moved = realistic(clean, 24.0, np.random.default_rng(3), s)
    # About as many weights move as in the measured takes (the clean track moves two),
    # beyond the blinks and speech that a capture adds.
    assert len(_moving(clean)) == 2
    blink_jaw = {IDX["eyeBlinkLeft"], IDX["eyeBlinkRight"], IDX["jawOpen"]}
    assert len(_moving(moved, 0.2) - blink_jaw - _moving(clean)) >= 3


def test_the_numpy_rollout_is_the_onnx_rollout(tmp_path):
    """What the training rolls out is what ``blendshape_rollout.onnx`` computes."""
    from stimuli_gen.methods.networks import OnnxModel

    rng = np.random.default_rng(0)
    n_in = 52 + 3 * 4
    net = MLP((n_in, 16, 4), seed=1)
    net.fit(rng.random((200, n_in)), rng.random((200, 4)), epochs=2)
    lo, hi, start = np.zeros(4), np.full(4, 0.7), np.full(4, 0.1)
    rollout_graph(net, tmp_path / "r.onnx", 3, lo, hi, start)
    w = rng.random((2, 30, 52))
    ours = rollout(net, w, 3, start, lo, hi)
    onnx = OnnxModel(tmp_path / "r.onnx")
    for k in range(2):
        np.testing.assert_allclose(ours[k], onnx.run(w[k])["y"], atol=1e-5)


def test_resumed_training_keeps_the_scaling_and_needs_a_trained_network():
    rng = np.random.default_rng(0)
    x, y = rng.random((100, 3)), rng.random((100, 2))
    net = MLP((3, 8, 2), seed=0)
    with pytest.raises(ValueError, match="already trained"):
        net.fit(x, y, epochs=1, resume=1)
    net.fit(x, y, epochs=2)
    mean = net.x_mean.copy()
    net.fit(x * 10, y, epochs=1, resume=1)
    np.testing.assert_array_equal(net.x_mean, mean)


def test_history_rows_put_the_earlier_inputs_and_outputs_newest_first():
    w = np.arange(8.0).reshape(4, 2)  # 4 frames of 2 weights
    c = 10 + np.arange(4.0)[:, None]  # 4 frames of 1 controller
    rows = history_rows(w, c, np.array([-1.0]), history=2)
    # [w_t, c_{t-1}, c_{t-2}]; neutral for the outputs before the first frame.
    np.testing.assert_array_equal(rows[0], [0, 1, -1, -1])
    np.testing.assert_array_equal(rows[2], [4, 5, 11, 10])
    np.testing.assert_array_equal(rows[3], [6, 7, 12, 11])


def test_smooth_targets_minimise_the_loss_with_the_second_difference():
    rng = np.random.default_rng(1)
    x, y, lam = rng.random((50, 3 + 3 * 4)), rng.random((50, 4)), 0.5
    t = smooth_targets(x, y, 3, lam)
    c1, c2 = x[:, 3:7], x[:, 7:11]

    def loss(yhat):
        return ((yhat - y) ** 2).sum() + lam * ((yhat - 2 * c1 + c2) ** 2).sum()

    # The blended target is the minimum: any step away from it costs more.
    for _ in range(5):
        assert loss(t) < loss(t + 1e-3 * rng.normal(size=t.shape))
    np.testing.assert_array_equal(smooth_targets(x, y, 3, 0.0), y)
    with pytest.raises(ValueError, match="at least two"):
        smooth_targets(x[:, : 3 + 4], y, 3, lam)


def test_mixed_takes_whole_regions_from_the_donor_and_is_seeded():
    from stimuli_gen.humans.performance import generate

    anger, joy = generate("05", "anger").weights, generate("05", "happiness").weights
    seen = set()
    for seed in range(12):
        w = mixed(anger, joy, np.random.default_rng(seed))
        np.testing.assert_array_equal(w, mixed(anger, joy, np.random.default_rng(seed)))
        theirs, own = [], []
        for name, idx in REGIONS.items():
            idx = list(idx)
            mine = np.array_equal(w[:, idx], anger[:, idx])
            donor = np.array_equal(w[:, idx], joy[:, idx])
            assert mine or donor, name  # a region is one take's, whole
            if donor and not mine:
                theirs.append(name)
            if mine and not donor:
                own.append(name)
        assert theirs and own  # some of each
        seen.add(tuple(theirs))
        rest = [i for i in range(len(ARKIT_52)) if not any(i in r for r in REGIONS.values())]
        np.testing.assert_array_equal(w[:, rest], anger[:, rest])  # gaze, tongue kept
    assert len(seen) > 3
    with pytest.raises(ValueError, match="shape"):
        mixed(anger, joy[:-1], np.random.default_rng(0))
