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
    assert metrics["databases"]["CBD"]["versions_per_take"] == 2 * (1 + SMALL.capture_copies)
    assert metrics["databases"]["CBD"]["held_faces"] == SMALL.held_faces
    bs = metrics["blendshape"]
    for kind in ("clean", "capture_like", "front_end", "held_clean", "held_front_end"):
        assert set(bs[kind]["jitter_mean_abs_second_difference"]) == {
            "autoregressive", "frame_by_frame", "ccvd"}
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
    import stimuli_gen.training.train as training

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(training, "ced3d", boom)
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


def test_the_network_over_the_frame_by_frame_one(small_models, tmp_path):
    """``blend_skip``: the frame-by-frame network is trained as before (the same bytes), the
    autoregressive one learns what it leaves, and its rollout graph equals its step graph
    run frame by frame."""
    import dataclasses
    import shutil

    out, _ = small_models
    copy = tmp_path / "models"
    shutil.copytree(out, copy)
    retrain_blendshape(copy, dataclasses.replace(SMALL, blend_skip=True), log=lambda _: None)
    config = json.loads((copy / "config.json").read_text())
    assert config["train"]["blend_skip"] is True
    files = config["files"]
    assert (copy / files["blendshape_frame"]).read_bytes() == \
        (out / files["blendshape_frame"]).read_bytes()
    assert (copy / files["blendshape"]).read_bytes() != (out / files["blendshape"]).read_bytes()
    method = Blendshape(Models(copy))
    weights = generate("07", "anger").weights[::2][:40]
    np.testing.assert_allclose(method.primary_controls(weights),
                               method.primary_controls_stepwise(weights), atol=1e-5)


def test_region_and_mix_versions_are_read_by_the_teacher(small_models, tmp_path):
    """``region_versions``: each HEVD take again with regions of the face at rest;
    ``mix_versions``: with regions from another emotion's take of the same actor;
    ``free_versions``: with random action units for its expression; ``coactive_versions``:
    with idle weights moving along; each has as its CCVD Interpolation's reading of its
    own renders, not the performed take's."""
    import dataclasses
    import shutil

    from stimuli_gen.training import train as training

    out, _ = small_models
    copy = tmp_path / "models"
    shutil.copytree(out, copy)
    cfg = dataclasses.replace(SMALL, region_versions=1, region_drop=1.0, mix_versions=1,
                              free_versions=1, coactive_versions=1, gaze_input=False)
    config = json.loads((copy / "config.json").read_text())
    run = training._Run(copy, cfg, None, lambda _: None, config["files"], {}, config)
    cbd, ccvd, actors, names, read = training._blendshape_databases(run)
    n = sum(r is not None for r in read)
    assert len(cbd) == len(ccvd) == len(read) == 5 * n
    changed = 0
    for k in range(n):
        r = n + k
        assert names[r] == f"{names[k]}-regions0" and actors[r] == actors[k]
        assert read[r] is None and cbd[r].shape == cbd[k].shape
        assert np.all(cbd[r] <= cbd[k] + 1e-12)           # regions at rest or weaker
        if not np.array_equal(cbd[r], cbd[k]):
            changed += 1
            assert not np.array_equal(ccvd[r], ccvd[k])    # the teacher read its render
    assert changed >= n // 2
    # A mix version is its take with whole regions of another of the actor's takes.
    by_name = dict(zip(names[:n], cbd[:n], strict=True))
    coactive_moved = coactive_changed = 0
    for k in range(n):
        # each take's mix, then free, then coactive version
        m, f, c = 2 * n + 3 * k, 2 * n + 3 * k + 1, 2 * n + 3 * k + 2
        assert names[c] == f"{names[k]}-coactive0" and actors[c] == actors[k]
        assert read[c] is None and np.all(cbd[c] >= cbd[k] - 1e-12)    # motion added
        # (none where the take already moves as many weights as the drawn count)
        coactive_moved += not np.array_equal(cbd[c], cbd[k])
        coactive_changed += not np.array_equal(ccvd[c], ccvd[k])
        assert names[m] == f"{names[k]}-mix0" and actors[m] == actors[k] and read[m] is None
        assert names[f] == f"{names[k]}-free0" and actors[f] == actors[k] and read[f] is None
        assert not np.array_equal(cbd[f], cbd[k]) and not np.array_equal(ccvd[f], ccvd[k])
        assert not np.array_equal(cbd[m], cbd[k])
        assert not np.array_equal(ccvd[m], ccvd[k])
        donors = [w for name, w in by_name.items() if name != names[k]
                  and name.split("-")[0] == actors[k] and name.split("-")[1] != "neutral"]
        assert any(np.all((cbd[m] == cbd[k]) | (cbd[m] == w)) for w in donors)
    assert coactive_moved >= n // 2
    assert coactive_changed >= n // 2                 # the teacher read their renders
    metrics = retrain_blendshape(copy, cfg, log=lambda _: None)
    assert metrics["databases"]["CBD"]["coactive_versions"] == n
    assert metrics["blendshape"]["coactive_versions"] == 1
    # Trained without gaze, the network is told so and reads none.
    assert metrics["blendshape"]["gaze_input"] is False
    assert json.loads((copy / "config.json").read_text())["gaze_input"] is False
    from stimuli_gen.humans.arkit import GAZE
    from stimuli_gen.methods.blendshape import Blendshape
    from stimuli_gen.methods.models import Models

    bs = Blendshape(Models(copy))
    looking = cbd[0].copy()
    looking[:, list(GAZE)] = 0.8
    np.testing.assert_array_equal(bs.primary_controls(looking), bs.primary_controls(cbd[0]))
    assert metrics["databases"]["CBD"]["region_versions"] == n
    assert metrics["databases"]["CBD"]["mix_versions"] == n
    assert metrics["databases"]["CBD"]["free_versions"] == n
    assert metrics["blendshape"]["region_versions"] == 1
    assert metrics["blendshape"]["mix_versions"] == 1
    assert metrics["blendshape"]["free_versions"] == 1


def test_held_faces_are_read_by_the_teacher_and_by_the_front_end(small_models):
    """Still faces on the HEVD actors in turn: the teacher's reading of each face's render
    is its target, the front end's reading of it one of its inputs."""
    from stimuli_gen.training import train as training

    out, _ = small_models
    config = json.loads((out / "config.json").read_text())
    run = training._Run(out, SMALL, None, lambda _: None, config["files"], {}, config)
    held = training._held_faces(run)
    n = SMALL.held_faces
    assert held.weights.shape == held.read.shape == (n, 52) and held.ccvd.shape[0] == n
    assert list(held.actors) == [SMALL.hevd_actors[i % 2] for i in range(n)]
    assert held.found.mean() >= 0.9
    # the front end reads each face's own weights (0.25 against 0.05 for the next face's),
    # the teacher gives each face its own controls
    read, shown = held.read[held.found], held.weights[held.found]

    def corr(a, b):
        return np.mean([np.corrcoef(x, y)[0, 1] for x, y in zip(a, b, strict=True)])

    assert corr(read, shown) > corr(read, np.roll(shown, 1, axis=0)) + 0.1
    assert len({tuple(np.round(c, 5)) for c in held.ccvd}) == n
    again = training._held_faces(run)
    np.testing.assert_array_equal(again.ccvd, held.ccvd)
    np.testing.assert_array_equal(again.read, held.read)
