"""The methods and their networks: eq. 2, the classifier's export, the rollout, keyframes,
and the one interface every method follows (start/step for a stream, run for a take)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from emostudy.protocol import EMOTIONS
from stimuli_gen.methods.base import Take
from stimuli_gen.methods.blendshape import Blendshape
from stimuli_gen.methods.interpolation import Interpolation
from stimuli_gen.methods.models import MODELS_DIR, Models
from stimuli_gen.methods.networks import OnnxModel
from stimuli_gen.training.mlp import MLP
from stimuli_gen.training.mlp_onnx import rollout_graph


def test_eq2_gradient_matches_finite_differences():
    rng = np.random.default_rng(0)
    net = MLP((4, 6, 5), seed=0, loss="eq2")
    out = rng.normal(size=(3, 5))
    target = rng.random((3, 5))
    grad = net._grad(out, target)
    eps = 1e-6
    for i in range(3):
        for j in range(5):
            up, down = out.copy(), out.copy()
            up[i, j] += eps
            down[i, j] -= eps
            # _loss is the batch mean; the per-sample gradient is 3 × its derivative.
            num = 3 * (net._loss(up, target) - net._loss(down, target)) / (2 * eps)
            assert grad[i, j] == pytest.approx(num, abs=1e-6)


def test_eq2_learns_proportions_and_exports(tmp_path):
    rng = np.random.default_rng(1)
    x = rng.normal(size=(400, 3))
    lo, hi = np.zeros(4), np.full(4, 2.0)
    # Targets whose proportions depend on x and whose sum is constant: eq. 2's blind spot
    # (the sum) is then known, and the fit should be close.
    logits = np.c_[x, -x.sum(1)]
    share = np.exp(logits) / np.exp(logits).sum(1, keepdims=True)
    y = lo + share * 2.0 * (hi - lo) / 2
    net = MLP((3, 16, 4), seed=0, loss="eq2")
    hist = net.fit(x, y, epochs=60, batch=10, lr=0.05, y_range=(lo, hi))
    assert hist[-1] < hist[0]
    pred = net.predict(x)
    assert np.abs(pred - y).mean() < 0.05
    net.to_onnx(tmp_path / "eq2.onnx")
    onnx_pred = OnnxModel(tmp_path / "eq2.onnx")(x)
    np.testing.assert_allclose(onnx_pred, pred, atol=1e-5)
    with pytest.raises(ValueError, match="y_range"):
        MLP((3, 4), loss="eq2").fit(x, y)


def test_classifier_onnx_matches_torch(tmp_path):
    from stimuli_gen.methods.networks import ExpressionClassifier
    from stimuli_gen.training.classifier import build_network, export_onnx, torch_outputs

    net = build_network(seed=3).eval()
    images = np.random.default_rng(0).integers(0, 256, (5, 64, 64)).astype(np.uint8)
    export_onnx(net, tmp_path / "c.onnx")
    probs, emb = ExpressionClassifier(tmp_path / "c.onnx")(images)
    t_probs, t_emb = torch_outputs(net, images)
    assert probs.shape == (5, len(EMOTIONS)) and emb.shape == (5, 512)
    np.testing.assert_allclose(probs, t_probs, atol=1e-5)
    np.testing.assert_allclose(emb, t_emb, atol=1e-4, rtol=1e-4)
    np.testing.assert_allclose(probs.sum(1), 1.0, atol=1e-5)
    with pytest.raises(ValueError, match="N × 64 × 64"):
        ExpressionClassifier(tmp_path / "c.onnx")(np.zeros((2, 32, 32)))


def test_rollout_scan_equals_the_stepwise_loop(tmp_path):
    rng = np.random.default_rng(2)
    c, h, w = 5, 3, 7
    n_in = w + h * c
    net = MLP((n_in, 12, c), seed=1)
    net.fit(rng.random((200, n_in)), rng.random((200, c)), epochs=2)
    lo, hi, start = np.zeros(c), np.full(c, 0.8), np.full(c, 0.1)
    net.to_onnx(tmp_path / "step.onnx")
    rollout_graph(net, tmp_path / "roll.onnx", h, lo, hi, start)
    step, roll = OnnxModel(tmp_path / "step.onnx"), OnnxModel(tmp_path / "roll.onnx")
    weights = rng.random((30, w))
    past, expected = [start] * h, []
    for wt in weights:
        y = np.clip(step(np.concatenate([wt, *past])[None])[0], lo, hi)
        expected.append(y)
        past = [y, *past[:-1]]  # newest first
    got = roll.run(weights.astype(np.float32))["y"]
    np.testing.assert_allclose(got, np.array(expected), atol=1e-6)
    # The feedback matters: the same weights with another start give other outputs.
    rollout_graph(net, tmp_path / "roll2.onnx", h, lo, hi, np.zeros(c))
    assert not np.allclose(OnnxModel(tmp_path / "roll2.onnx")(weights)[:3], got[:3])
    with pytest.raises(ValueError, match="inputs"):
        rollout_graph(net, tmp_path / "bad.onnx", n_in, lo, hi, start)


def test_committed_models_are_complete_and_their_metrics_recorded():
    models = Models()
    for name, file in models.config["files"].items():
        assert (MODELS_DIR / file).is_file(), name
    metrics = json.loads((MODELS_DIR / "metrics.json").read_text())
    assert set(metrics["adaptation"]) == set(models.secondaries)
    # As recorded at training (0.75 humans, 0.95-0.98 characters, observer 0.98).
    assert metrics["classifier"]["human_test_accuracy"] > 0.7
    assert min(metrics["classifier"]["character_test_accuracy"].values()) > 0.9
    assert metrics["observer"]["test_accuracy"] > 0.9


@pytest.mark.parametrize("cid", ["nova", "kip"])
def test_the_committed_classifiers_read_fresh_renders_as_recorded(cid):
    """Renders of a seed no training used (20 per emotion): the classifier and the observer
    read them about as their metrics say (seeded: 0.97-0.99 both)."""
    from stimuli_gen.methods.networks import ExpressionClassifier
    from stimuli_gen.training.steps.character_sets import ced_set

    models = Models()
    db, images = ced_set(cid, 140, seed=4242)
    observer = ExpressionClassifier(MODELS_DIR / models.config["files"]["observer"])
    for reader in (models.classifier, observer):
        assert np.mean(reader(images)[0].argmax(1) == db.labels) >= 0.9


def test_the_committed_models_were_trained_with_the_default_settings():
    """A plain `emostudy train` uses the settings the committed models record, so that it
    retrains them (a default changed without retraining, or the reverse, fails here). The
    record also names the switches of variants since removed, each at its off value
    (docs/decisions/0002-blendshape-variants.md)."""
    from dataclasses import asdict

    from stimuli_gen.training.train import TrainConfig

    defaults = {k: v for k, v in asdict(TrainConfig()).items() if k != "workers"}
    record = Models().config["train"]
    assert {k: record[k] for k in defaults} == json.loads(json.dumps(defaults))
    assert {k: v for k, v in record.items() if k not in defaults} == {
        "input_window": 0,
        "coactive_versions": 0,
        "gaze_input": True,
        "held_faces": 0,
        "held_frames": 24,
        "blend_skip": False,
        "blend_tau": 0.5,
    }


def test_committed_blendshape_rollout_equals_stepwise():
    bs = Blendshape(Models())
    w = np.random.default_rng(0).random((40, 52)) * 0.5
    np.testing.assert_allclose(bs.primary_controls(w), bs.primary_controls_stepwise(w), atol=1e-5)


@pytest.mark.parametrize("setting", [{"input_window": 1}, {"gaze_input": False}])
def test_a_models_folder_of_a_removed_variant_is_refused(tmp_path, setting):
    """Networks trained with an input window or without gaze (variants not adopted) are
    refused by name, not run as if they were the shipped kind."""
    import shutil

    from emostudy.errors import InputError

    folder = tmp_path / "models"
    shutil.copytree(MODELS_DIR, folder)
    config = json.loads((folder / "config.json").read_text())
    (folder / "config.json").write_text(json.dumps({**config, **setting}))
    with pytest.raises(InputError, match="config.json: trained with input_window"):
        Blendshape(Models(folder))


def test_the_committed_blendshape_network_reads_the_gaze():
    from stimuli_gen.humans.arkit import ARKIT_52, GAZE

    assert sorted(ARKIT_52[i] for i in GAZE) == sorted(
        f"eyeLook{d}{s}" for d in ("Up", "Down", "In", "Out") for s in ("Left", "Right")
    )
    w = np.random.default_rng(5).random((30, 52)) * 0.5
    looking = w.copy()
    looking[:, list(GAZE)] = 0.9
    bs = Blendshape(Models())
    assert not np.allclose(bs.primary_controls(w), bs.primary_controls(looking))
    assert bs.primary_controls(w[:0]).shape[0] == 0


def test_interpolation_keyframes_and_linear_inbetweens():
    models = Models()
    interp = Interpolation(models, keyframe_fps=4)
    n, fps = 105, 30.0
    calls = []

    def inputs(idx):
        calls.append(idx)
        return np.random.default_rng(len(idx)).integers(0, 256, (len(idx), 64, 64)).astype(np.uint8)

    landmarks = np.tile(models.space("human").reference, (n, 1, 1))
    take = Take(np.zeros((n, 52)), landmarks, inputs, fps)
    out = interp.run(take)
    idx = calls[0]
    # Every 0.25 s (7.5 source frames, rounded) and the last frame.
    assert idx[0] == 0 and idx[-1] == n - 1 and np.all(np.diff(idx) <= 8)
    # The rate is a setting (the paper: 3-4 fps): half the rate, about half the keyframes.
    assert len(Interpolation(models, keyframe_fps=2).keyframes(take)) == len(idx) // 2 + 1
    assert set(out) == {models.primary, *models.secondaries}
    primary = out[models.primary]
    assert primary.shape[0] == 84  # 3.47 s at 24 fps
    t_out = np.arange(84) / 24
    key = interp.models.adapt(interp.primary_controls(inputs(idx), landmarks[idx]))
    for j in range(primary.shape[1]):
        np.testing.assert_allclose(
            primary[:, j], np.interp(t_out, idx / fps, key[models.primary][:, j])
        )


def test_real_faces_and_our_renders_are_read_by_their_own_classifier():
    """A tracked take (a real face) is read by the real-face classifier, a rendered one
    (our recordings) by the one fine-tuned on our renders; each keyframe's controllers
    are that classifier's probabilities through the transfer network."""
    models = Models()
    interp = Interpolation(models)
    rng = np.random.default_rng(5)
    faces = rng.integers(0, 256, (3, 64, 64)).astype(np.uint8)
    landmarks = np.tile(models.space("human").reference, (3, 1, 1))
    for tracked, clf in (
        (True, models.human_classifier),
        (False, models.rendered_human_classifier),
    ):
        probs, _ = clf(faces)
        x = np.c_[probs, interp.features(landmarks, tracked)]
        want = models.clamp(models.primary, interp.transfer(x))
        np.testing.assert_allclose(interp.primary_controls(faces, landmarks, tracked), want)
    assert not np.allclose(
        models.human_classifier(faces)[0], models.rendered_human_classifier(faces)[0], atol=1e-3
    )


def _take_of(perf, models) -> tuple[Take, np.ndarray]:
    """A generated take with its renders' face inputs (each frame its own keyframe)."""
    from stimuli_gen.humans.recordings import render_performance
    from stimuli_gen.render.renderer import Renderer
    from stimuli_gen.render.snapshots import face_inputs

    frames, marks = render_performance(perf, Renderer(256, samples=0))
    faces = face_inputs(frames, marks, np.arange(len(frames)))
    return Take(perf.weights, marks * 2.0, lambda idx: faces[idx], perf.fps), faces


def test_every_method_is_found_by_name_and_streams_what_it_runs():
    """The same objects serve a whole take (run) and a stream (start/step): for the baseline
    and Blendshape a stream of the take's frames gives the take's controllers; for
    Interpolation a step is a keyframe of run."""
    from stimuli_gen.humans.arkit import BlendshapeTrack
    from stimuli_gen.humans.performance import generate
    from stimuli_gen.methods import METHOD_CLASSES, Frame, available_methods, make_method
    from stimuli_gen.methods.base import Method

    models = Models()
    assert available_methods() == ["baseline", "interpolation", "blendshape"]
    assert all(issubclass(METHOD_CLASSES[m], Method) for m in available_methods())
    with pytest.raises(ValueError, match="unknown method 'faceware'"):
        make_method("faceware", models)
    perf = generate("02", "happiness")
    perf = type(perf)(**{**perf.__dict__, "weights": perf.weights[:30], "head": perf.head[:30]})
    w24 = BlendshapeTrack(perf.weights, perf.fps).resample(24).weights
    take24 = Take(w24, np.zeros((len(w24), 68, 2)), lambda i: None, 24.0)
    for name in ("baseline", "blendshape"):
        method = make_method(name, models, ["nova", "kip"])
        whole = method.run(take24)
        assert set(whole) == {"nova", "kip"}
        method.start()
        streamed = [method.step(Frame(w)) for w in w24]
        for cid in whole:
            np.testing.assert_allclose(
                np.stack([s[cid] for s in streamed]), whole[cid], atol=1e-5, err_msg=f"{name} {cid}"
            )
        method.start()  # a new stream forgets the old one's history
        np.testing.assert_allclose(method.step(Frame(w24[0]))["kip"], whole["kip"][0], atol=1e-5)
    interp = make_method("interpolation", models, ["tess"])
    assert interp.reads == {"image", "landmarks"}
    take, grey = _take_of(perf, models)
    idx = interp.keyframes(take)
    key = interp.models.adapt(interp.primary_controls(grey[idx], take.landmarks[idx]), ["tess"])[
        "tess"
    ]
    for row, k in enumerate(idx[:3]):
        step = interp.step(Frame(perf.weights[k], take.landmarks[k], grey[k]))["tess"]
        np.testing.assert_allclose(step, key[row], atol=1e-6)


def test_a_fourth_method_is_one_class():
    """A subclass with a name registers itself; make_method builds it like the others."""
    from stimuli_gen.methods import METHOD_CLASSES, Frame, make_method
    from stimuli_gen.methods.base import Method

    class Neutral(Method):
        name = "neutral_test"

        def step(self, frame):
            return {c: self.models.rig(c).vector({}) for c in self.characters}

        def run(self, take):
            return {
                c: np.tile(v, (len(take.weights), 1))
                for c, v in self.step(Frame(take.weights[0])).items()
            }

    try:
        method = make_method("neutral_test", Models(), ["bruno"])
        out = method.run(Take(np.zeros((5, 52)), np.zeros((5, 68, 2)), lambda i: None, 24.0))
        assert out["bruno"].shape == (5, len(Models().rig("bruno").names))
    finally:
        METHOD_CLASSES.pop("neutral_test", None)


def test_a_method_without_step_fails_where_it_is_defined():
    from stimuli_gen.methods import METHOD_CLASSES
    from stimuli_gen.methods.base import Method

    with pytest.raises(TypeError, match="'half_test'.*does not define step"):

        class Half(Method):
            name = "half_test"

            def run(self, take):
                return {}

    assert "half_test" not in METHOD_CLASSES
    with pytest.raises(TypeError, match="abstract"):
        Method(None)  # the interface itself is no method


def test_unknown_characters_are_refused_by_the_models():
    with pytest.raises(ValueError, match="unknown character 'robot'"):
        Models().adapt(np.zeros((1, len(Models().rig("nova").names))), ["robot"])
