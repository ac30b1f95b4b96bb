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
from stimuli_gen.training.train import SMALL, retrain_blendshape, train

pytestmark = pytest.mark.slow  # trains the small models once (about 30 s)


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
    assert set(config["features"]) == {"human", "nova", "tess", "bruno", "kip", "human_tracked_map"}
    assert np.asarray(config["features"]["human_tracked_map"]).shape == (10, 9)
    assert json.loads((out / "metrics.json").read_text()) == json.loads(json.dumps(metrics))
    assert set(metrics["adaptation"]) == {"tess", "bruno", "kip"}
    assert set(metrics["transfer"]) == {"eq2", "mse"}
    table = metrics["matching_human_primary"]
    assert table[0]["method"].startswith("two-step") and len(table) == 3 + len(
        SMALL.combined_weights
    )
    assert metrics["databases"]["CCVD"]["frames"] == metrics["databases"]["CBD"]["frames"] > 0
    assert metrics["databases"]["CBD"]["versions_per_take"] == 2 * (1 + SMALL.capture_copies)
    bs = metrics["blendshape"]
    for kind in ("clean", "capture_like", "front_end"):
        assert set(bs[kind]["jitter_mean_abs_second_difference"]) == {
            "autoregressive",
            "frame_by_frame",
            "ccvd",
        }
        assert set(bs[kind]["rmse_vs_ccvd"]) == {"autoregressive", "frame_by_frame"}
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
    import stimuli_gen.training.steps.character_sets as step2

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(step2, "ced3d", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        train(out, SMALL, log=lambda _: None)
    assert (out / "config.json").read_text() == "{}"
    assert [p.name for p in tmp_path.iterdir()] == ["models"]


def test_the_blendshape_step_alone_replaces_only_its_networks(small_models, tmp_path):
    """``emostudy train --only blendshape``: the same step on the folder as it is gives the
    same bytes as the full training, and touches no other file."""
    import shutil

    out, _ = small_models
    copy = tmp_path / "models"
    shutil.copytree(out, copy)
    before = {f.name: f.read_bytes() for f in copy.iterdir()}
    metrics = retrain_blendshape(copy, SMALL, log=lambda _: None)
    after = {f.name: f.read_bytes() for f in copy.iterdir()}
    assert set(after) == set(before)
    for name in after:
        if name not in ("metrics.json", "config.json"):
            assert after[name] == before[name], name
    assert metrics["blendshape"] == json.loads(before["metrics.json"])["blendshape"]
    with pytest.raises(FileNotFoundError, match="not a models folder"):
        retrain_blendshape(tmp_path / "nothing", SMALL, log=lambda _: None)


def test_region_and_mix_versions_are_read_by_the_teacher(small_models, tmp_path):
    """``region_versions``: each HEVD take again with regions of the face at rest;
    ``mix_versions``: with regions from another emotion's take of the same actor;
    ``free_versions``: with random action units for its expression; each has as its CCVD
    Interpolation's reading of its own renders, not the performed take's."""
    import dataclasses
    import shutil

    from stimuli_gen.training.steps.blendshape_data import blendshape_data
    from stimuli_gen.training.steps.run import Run

    out, _ = small_models
    copy = tmp_path / "models"
    shutil.copytree(out, copy)
    cfg = dataclasses.replace(
        SMALL, region_versions=1, region_drop=1.0, mix_versions=1, free_versions=1
    )
    config = json.loads((copy / "config.json").read_text())
    run = Run(copy, cfg, None, lambda _: None, config["files"], {}, config)
    data = blendshape_data(run)
    cbd, ccvd, actors, names, n = data.cbd, data.ccvd, data.actors, data.names, data.performed
    assert len(cbd) == len(ccvd) == len(names) == 4 * n and len(data.read) == n
    changed = 0
    for k in range(n):
        r = n + k
        assert names[r] == f"{names[k]}-regions0" and actors[r] == actors[k]
        assert cbd[r].shape == cbd[k].shape
        assert np.all(cbd[r] <= cbd[k] + 1e-12)  # regions at rest or weaker
        if not np.array_equal(cbd[r], cbd[k]):
            changed += 1
            assert not np.array_equal(ccvd[r], ccvd[k])  # the teacher read its render
    assert changed >= n // 2
    # A mix version is its take with whole regions of another of the actor's takes.
    by_name = dict(zip(names[:n], cbd[:n], strict=True))
    for k in range(n):
        m, f = 2 * n + 2 * k, 2 * n + 2 * k + 1  # each take's mix, then free version
        assert names[m] == f"{names[k]}-mix0" and actors[m] == actors[k]
        assert names[f] == f"{names[k]}-free0" and actors[f] == actors[k]
        assert not np.array_equal(cbd[f], cbd[k]) and not np.array_equal(ccvd[f], ccvd[k])
        assert not np.array_equal(cbd[m], cbd[k])
        assert not np.array_equal(ccvd[m], ccvd[k])
        donors = [
            w
            for name, w in by_name.items()
            if name != names[k]
            and name.split("-")[0] == actors[k]
            and name.split("-")[1] != "neutral"
        ]
        assert any(np.all((cbd[m] == cbd[k]) | (cbd[m] == w)) for w in donors)
    metrics = retrain_blendshape(copy, cfg, log=lambda _: None)
    assert metrics["databases"]["CBD"]["region_versions"] == n
    assert metrics["databases"]["CBD"]["mix_versions"] == n
    assert metrics["databases"]["CBD"]["free_versions"] == n
    assert metrics["blendshape"]["region_versions"] == 1
    assert metrics["blendshape"]["mix_versions"] == 1
    assert metrics["blendshape"]["free_versions"] == 1


def test_an_imported_characters_training_shares_the_full_trainings_steps():
    """``train --character`` calls the same step functions as ``emostudy train`` (one
    implementation each): the adaptation pairs and network, the observer's sets."""
    import inspect

    from stimuli_gen.training import character

    source = inspect.getsource(character.train_character)
    for name in (
        "ced_set",
        "adaptation_job",
        "adaptation_metrics",
        "observer_set",
        "observer_metrics",
        "neutral_landmarks",
    ):
        assert f"{name}(" in source, name
