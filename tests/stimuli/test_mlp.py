"""The MLPs: numpy training lowers the loss, ONNX in onnxruntime gives the numpy outputs."""

from __future__ import annotations

import numpy as np

from stimuli_gen.methods.networks import OnnxModel
from stimuli_gen.training.mlp import MLP


def _problem(n=600, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1, 1, (n, 6))
    y = np.c_[np.sin(2 * x[:, 0]) + x[:, 1] * x[:, 2], np.maximum(x[:, 3], 0) - x[:, 4],
              0.5 * x[:, 5] ** 2]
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




def test_a_skip_network_is_added_and_exported(tmp_path):
    """With ``skip`` (a trained network of the first inputs) the network learns what the
    skip leaves of the targets, standardised by the targets' own spread, and adds the
    skip's output to its own: the same network as one trained without it on the targets
    minus the skip's outputs (scaled alike), rollout rounds (``resume``) included. The
    ONNX graph adds the same network."""
    x, y = _problem(300)
    first = MLP((4, 8, 3), seed=5)
    first.fit(x[:, :4], y, epochs=2)
    left = y - first.predict(x[:, :4])
    net = MLP((6, 16, 3), seed=3, skip=first)
    net.fit(x, y, epochs=3)
    assert np.array_equal(net.y_sd, y.std(0))
    plain = MLP((6, 16, 3), seed=3)
    plain.x_mean, plain.x_sd, plain.y_mean, plain.y_sd = net.x_mean, net.x_sd, net.y_mean, net.y_sd
    plain._sgd(x, (left - net.y_mean) / net.y_sd, 3, 10, 0.01, None, None)
    assert all(np.array_equal(u, v) for u, v in zip(net.weights, plain.weights, strict=True))
    np.testing.assert_allclose(net.predict(x), plain.predict(x) + first.predict(x[:, :4]),
                               rtol=0, atol=1e-12)
    net.fit(x, y, epochs=1, resume=1)
    plain.fit(x, left, epochs=1, resume=1)
    assert all(np.array_equal(u, v) for u, v in zip(net.weights, plain.weights, strict=True))
    np.testing.assert_allclose(OnnxModel(net.to_onnx(tmp_path / "s.onnx"))(x[:50]),
                               net.predict(x[:50]), atol=1e-4)
    assert not np.allclose(net.predict(x[:50]), plain.predict(x[:50]), atol=1e-2)
