"""The MLPs: numpy training lowers the loss, ONNX in onnxruntime gives the numpy outputs."""

from __future__ import annotations

import numpy as np
import pytest

from stimuli_gen.methods.networks import OnnxModel
from stimuli_gen.training.mlp import MLP


def _problem(n=600, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1, 1, (n, 6))
    y = np.c_[
        np.sin(2 * x[:, 0]) + x[:, 1] * x[:, 2],
        np.maximum(x[:, 3], 0) - x[:, 4],
        0.5 * x[:, 5] ** 2,
    ]
    return x, y


def test_training_learns_a_nonlinear_map():
    x, y = _problem()
    net = MLP((6, 32, 32, 3), seed=1)
    losses = net.fit(x, y, epochs=30, batch=10, lr=0.01)
    assert losses[-1] < 0.25 * losses[0]
    xt, yt = _problem(200, seed=5)
    baseline = np.mean((yt - y.mean(0)) ** 2)
    assert np.mean((net.predict(xt) - yt) ** 2) < 0.2 * baseline


def test_same_seed_same_network():
    x, y = _problem(100)
    a, b = MLP((6, 8, 8, 3), seed=2), MLP((6, 8, 8, 3), seed=2)
    a.fit(x, y, epochs=3)
    b.fit(x, y, epochs=3)
    assert all(np.array_equal(u, v) for u, v in zip(a.weights, b.weights, strict=True))


def test_onnx_matches_numpy(tmp_path):
    x, y = _problem(300)
    net = MLP((6, 16, 16, 3), seed=3)
    net.fit(x, y, epochs=5)
    path = net.to_onnx(tmp_path / "net.onnx")
    run = OnnxModel(path)
    assert np.allclose(run(x[:50]), net.predict(x[:50]), atol=1e-4)
    assert run(x[0]).shape == (1, 3)
    assert path.read_bytes() == net.to_onnx(tmp_path / "again.onnx").read_bytes()


def _recurrent_problem(takes=24, frames=30, seed=0):
    """Targets that lag their inputs (y_t = 0.6 y_{t-1} + 0.4 tanh(w_t A)): a network that
    sees only w_t cannot follow them, one that sees its own last outputs can."""
    rng = np.random.default_rng(seed)
    a = rng.normal(0, 1, (4, 2))
    w = np.cumsum(rng.normal(0, 0.3, (takes, frames, 4)), axis=1)
    y = np.zeros((takes, frames, 2))
    for t in range(frames):
        y[:, t] = 0.4 * np.tanh(w[:, t] @ a) + (0.6 * y[:, t - 1] if t else 0)
    return w, y


def _history_inputs(w, y, history):
    pad = np.concatenate([np.zeros((len(w), history, y.shape[2])), y], axis=1)
    past = [pad[:, history - k : pad.shape[1] - k] for k in range(1, history + 1)]
    return np.concatenate([w, *past], axis=2).reshape(-1, w.shape[2] + history * y.shape[2])


def _rolled(net, w, history, lo, hi):
    past = [np.zeros((len(w), net.sizes[-1]))] * history
    out = []
    for t in range(w.shape[1]):
        y = np.clip(net.predict(np.hstack([w[:, t], *past])), lo, hi)
        out.append(y)
        past = [y, *past[:-1]]
    return np.stack(out, axis=1)


def test_rollout_gradient_equals_finite_differences():
    w, y = _recurrent_problem(takes=3, frames=7)
    h, lo, hi = 2, np.full(2, -0.5), np.full(2, 0.5)  # some outputs clamped
    net = MLP((4 + 2 * h, 8, 8, 2), seed=1)
    net.fit(_history_inputs(w, y, h), y.reshape(-1, 2), epochs=1)
    loss, grads = net._rollout_grad(w, y, h, np.zeros(2), lo, hi, 0.3)
    rng = np.random.default_rng(4)
    for p, g in zip([*net.weights, *net.biases], grads, strict=True):
        for _ in range(4):
            i = tuple(int(rng.integers(0, s)) for s in p.shape)
            old, eps = p[i], 1e-6
            p[i] = old + eps
            up = net._rollout_grad(w, y, h, np.zeros(2), lo, hi, 0.3)[0]
            p[i] = old - eps
            down = net._rollout_grad(w, y, h, np.zeros(2), lo, hi, 0.3)[0]
            p[i] = old
            numeric = (up - down) / (2 * eps)
            assert abs(numeric - g[i]) <= 1e-5 * max(1e-3, abs(numeric) + abs(g[i]))


def test_training_through_the_rollout_brings_it_nearer_the_targets():
    w, y = _recurrent_problem()
    h, lo, hi = 2, np.full(2, -5.0), np.full(2, 5.0)
    net = MLP((4 + 2 * h, 16, 16, 2), seed=2)
    net.fit(_history_inputs(w, y, h), y.reshape(-1, 2), epochs=3)  # teacher forcing only
    before = np.sqrt(np.mean((_rolled(net, w, h, lo, hi) - y) ** 2))
    losses = net.fit_rollout(w, y, h, np.zeros(2), lo, hi, epochs=30, lr=3e-3, batch=6)
    after = np.sqrt(np.mean((_rolled(net, w, h, lo, hi) - y) ** 2))
    assert losses[-1] < losses[0] and after < 0.7 * before
    again = MLP((4 + 2 * h, 16, 16, 2), seed=2)
    again.fit(_history_inputs(w, y, h), y.reshape(-1, 2), epochs=3)
    again.fit_rollout(w, y, h, np.zeros(2), lo, hi, epochs=30, lr=3e-3, batch=6)
    assert all(np.array_equal(u, v) for u, v in zip(net.weights, again.weights, strict=True))


def test_training_through_the_rollout_takes_takes_of_several_lengths():
    # The takes (30 frames) and the held faces (12) train together, each batch of one.
    w, y = _recurrent_problem(takes=34)
    w, y, w2, y2 = w[:24], y[:24], w[24:, :12], y[24:, :12]
    h, lo, hi = 2, np.full(2, -5.0), np.full(2, 5.0)

    def trained(groups_w, groups_y, as_array=False):
        net = MLP((4 + 2 * h, 16, 16, 2), seed=2)
        pairs = list(zip(groups_w, groups_y, strict=True))
        net.fit(
            np.vstack([_history_inputs(a, b, h) for a, b in pairs]),
            np.vstack([b.reshape(-1, 2) for b in groups_y]),
            epochs=3,
        )
        before = [np.sqrt(np.mean((_rolled(net, a, h, lo, hi) - b) ** 2)) for a, b in pairs]
        given = (groups_w[0], groups_y[0]) if as_array else (groups_w, groups_y)
        net.fit_rollout(*given, h, np.zeros(2), lo, hi, epochs=30, lr=3e-3, batch=6)
        after = [
            np.sqrt(np.mean((_rolled(net, a, h, lo, hi) - b) ** 2))
            for a, b in zip(groups_w, groups_y, strict=True)
        ]
        return net, before, after

    net, before, after = trained([w, w2], [y, y2])
    assert after[0] < 0.7 * before[0] and after[1] < 0.7 * before[1]
    again, _, _ = trained([w, w2], [y, y2])
    assert all(np.array_equal(u, v) for u, v in zip(net.weights, again.weights, strict=True))
    alone, _, _ = trained([w], [y])  # the short takes are trained on too
    assert not np.allclose(alone.weights[0], net.weights[0])
    # one length in a list trains as the array does (the committed networks' batches)
    plain, _, _ = trained([w], [y], as_array=True)
    assert all(np.array_equal(u, v) for u, v in zip(alone.weights, plain.weights, strict=True))
    with pytest.raises(ValueError, match="targets"):
        net.fit_rollout([w, w2], [y, y2[:, :5]], h, np.zeros(2), lo, hi, 1, 1e-3)
    with pytest.raises(ValueError, match="2 groups of weights, 1 of targets"):
        net.fit_rollout([w, w2], [y], h, np.zeros(2), lo, hi, 1, 1e-3)


def test_training_through_the_rollout_refuses_what_it_cannot_run():
    w, y = _recurrent_problem(takes=2, frames=5)
    untrained = MLP((8, 4, 2))
    with pytest.raises(ValueError, match="mse"):
        untrained.fit_rollout(w, y, 2, np.zeros(2), -np.ones(2), np.ones(2), 1, 1e-3)
    net = MLP((8, 4, 2))
    net.fit(_history_inputs(w, y, 2), y.reshape(-1, 2), epochs=1)
    with pytest.raises(ValueError, match="history"):
        net.fit_rollout(w, y, 3, np.zeros(2), -np.ones(2), np.ones(2), 1, 1e-3)
