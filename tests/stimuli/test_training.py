"""``emostudy train`` end to end on tiny databases: every model written, usable, reported."""

from __future__ import annotations

import json

import numpy as np
import pytest

from stimuli_gen.humans.performance import generate
from stimuli_gen.methods.base import Take
from stimuli_gen.methods.blendshape import Blendshape
from stimuli_gen.methods.interpolation import Interpolation
from stimuli_gen.methods.models import Models
from stimuli_gen.training.train import SMALL, train

pytestmark = pytest.mark.slow     # trains the small models once (about 30 s)
@pytest.fixture(scope="module")
def small_models(tmp_path_factory):
    out = tmp_path_factory.mktemp("models") / "models"
    metrics = train(out, SMALL, log=lambda _: None)
    return out, metrics


def test_every_model_and_its_metrics_are_written(small_models):
    out, metrics = small_models
    config = json.loads((out / "config.json").read_text())
    for name, file in config["files"].items():
        assert (out / file).is_file(), name
    assert set(config["features"]) == {"human", "nova", "tess", "bruno", "kip",
                                       "human_tracked_map"}
    assert np.asarray(config["features"]["human_tracked_map"]).shape == (10, 9)
    assert json.loads((out / "metrics.json").read_text()) == json.loads(json.dumps(metrics))
    assert set(metrics["adaptation"]) == {"tess", "bruno", "kip"}
    assert set(metrics["transfer"]) == {"eq2", "mse"}
    table = metrics["matching_human_primary"]
    assert table[0]["method"].startswith("two-step") and len(table) == 3 + len(
        SMALL.combined_weights)
    assert metrics["databases"]["CCVD"]["frames"] == metrics["databases"]["CBD"]["frames"] > 0
    bs = metrics["blendshape"]
    assert set(bs["jitter_mean_abs_second_difference"]) == {"autoregressive", "frame_by_frame",
                                                           "ccvd"}
    # Even the smoke run's observer reads characters well above chance (1/7; seeded: 0.35).
    assert metrics["observer"]["test_accuracy"] > 0.2


def test_trained_models_drive_all_four_characters(small_models):
    out, _ = small_models
    models = Models(out)
    perf = generate("07", "surprise")
    grey = np.random.default_rng(0).integers(0, 256, (len(perf.weights), 64, 64), np.uint8)
    landmarks = np.tile(models.space("human").reference, (len(perf.weights), 1, 1))
    take = Take(perf.weights, landmarks, lambda idx: grey[idx], perf.fps)
    for solver in (Interpolation(models), Blendshape(models)):
        result = solver.run(take)
        assert set(result) == {"nova", "tess", "bruno", "kip"}
        from stimuli_gen.characters.assets_io import character

        for cid, controls in result.items():
            rig = character(cid).rig
            assert controls.shape == (84, len(rig.names))
            assert np.all(controls >= rig.lower - 1e-9) and np.all(controls <= rig.upper + 1e-9)


def test_a_failed_training_leaves_the_old_models(tmp_path, monkeypatch):
    out = tmp_path / "models"
    out.mkdir()
    (out / "config.json").write_text("{}")
    import stimuli_gen.training.train as training

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(training, "ced3d", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        train(out, SMALL, log=lambda _: None)
    assert (out / "config.json").read_text() == "{}"
    assert [p.name for p in tmp_path.iterdir()] == ["models"]
