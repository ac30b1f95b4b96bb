"""``emostudy train``: the databases and every network of the two solutions, from seeds.

The steps are the modules of :mod:`stimuli_gen.training.steps`, run in order by
:func:`train`; :func:`retrain_blendshape` runs step 6 alone on an existing models folder.
Everything is written to a fresh models folder (config.json, metrics.json, the .onnx
files), which replaces the old one only when all steps succeeded.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from emostudy.atomic import atomic_directory, atomic_write_text
from emostudy.progress import Progress
from stimuli_gen.humans.identities import HEVD_ACTORS
from stimuli_gen.training.steps.adaptation import adaptation
from stimuli_gen.training.steps.blendshape_data import blendshape_data
from stimuli_gen.training.steps.blendshape_net import blendshape_networks
from stimuli_gen.training.steps.character_sets import ced_set
from stimuli_gen.training.steps.classifiers import (
    expression_classifier,
    feature_spaces,
    human_classifiers,
)
from stimuli_gen.training.steps.human_set import human_set
from stimuli_gen.training.steps.observer import observer
from stimuli_gen.training.steps.run import PRIMARY, SECONDARIES, Run, split
from stimuli_gen.training.steps.transfer import transfer

__all__ = ["TrainConfig", "train", "retrain_blendshape", "SMALL", "FILES"]


@dataclass(frozen=True)
class TrainConfig:
    """Every setting of a training; the defaults made the committed models. Why each value
    is what it is: docs/methods.md (what we chose) and docs/decisions/ (what we did not)."""

    seed: int = 0
    # 1-3: the databases and the classifiers
    hed_per_class: int = 1000
    ced_size: int = 10_000
    test_fraction: float = 0.2
    finetune_per_character: int = 1500
    classifier_epochs: tuple[int, int] = (8, 4)  # on HED, then fine-tuned on CED-2D
    human_epochs: int = 8
    # The L2-SP pull toward the real-face weights: the classifier for real faces keeps
    # what they read; the one for our renders never reads a real face, so it has none.
    human_anchor: float = 0.1
    render_anchor: float = 0.0
    tracked_map_samples: int = 1500
    # 4-5: the two-step filter, the transfer and adaptation networks
    top_k: int = 30
    transfer_loss: str = "mse"  # what solution 1 uses (eq2 is trained too)
    transfer_hidden: tuple[int, ...] = (128, 128)
    transfer_epochs: int = 40
    adapt_hidden: tuple[int, ...] = (64, 64)
    adapt_epochs: int = 30
    combined_weights: tuple[float, ...] = (0.01, 0.1, 1.0)  # one-step rows of the table
    # 6: CBD/CCVD and the blendshape networks
    keyframe_fps: float = 4.0
    hevd_actors: tuple[str, ...] = HEVD_ACTORS  # the last is held out
    hevd_repetitions: int = 2
    capture_copies: int = 3  # capture-like versions of each take
    region_versions: int = 2  # versions with regions of the face left out
    region_drop: float = 0.8  # the highest rate at which a region is left out
    mix_versions: int = 2  # versions with regions from another emotion
    free_versions: int = 1  # versions whose expression is random action units
    blend_hidden: tuple[int, ...] = (128, 128)
    blend_epochs: int = 30
    blend_lr: float = 0.005
    history: int = 3  # fed-back controller vectors
    history_noise: float = 0.01  # SD of the noise on them (× each range)
    weights_noise: float = 0.5  # SD of the noise on the ARKit inputs (× their SD)
    smoothness: float = 0.3  # weight of the rollout's second difference
    rollout_rounds: int = 5  # DAgger rounds on the network's own rollouts
    rollout_epochs: int = 14
    rollout_lr_decay: float = 0.6  # round r trains at blend_lr × decay^r
    rollout_bptt_epochs: int = 10  # then through whole rollouts (0: none)
    rollout_bptt_lr: float = 1e-3
    # 7: the observer
    observer_per_character: int = 2500
    observer_epochs: int = 6
    workers: int | None = field(default=None, compare=False)

    def record(self) -> dict[str, Any]:
        """The settings as config.json and metrics.json record them."""
        return {k: v for k, v in asdict(self).items() if k != "workers"}


# Small enough for the tests (about a minute); the same steps as the shipped models'.
SMALL = TrainConfig(
    hed_per_class=40,
    ced_size=420,
    finetune_per_character=200,
    classifier_epochs=(3, 2),
    human_epochs=1,
    tracked_map_samples=60,
    observer_per_character=140,
    observer_epochs=2,
    top_k=10,
    transfer_epochs=5,
    adapt_epochs=4,
    blend_epochs=4,
    capture_copies=1,
    region_versions=1,
    rollout_rounds=1,
    rollout_epochs=1,
    rollout_bptt_epochs=1,
    hevd_actors=HEVD_ACTORS[:2],
    hevd_repetitions=1,
)

# The models folder's files by role (config.json's "files").
FILES = {
    "classifier": "classifier.onnx",
    "human_classifier": "human_classifier.onnx",
    "rendered_human_classifier": "human_classifier_renders.onnx",
    "observer": "observer.onnx",
    "transfer_eq2": "transfer_eq2.onnx",
    "transfer_mse": "transfer_mse.onnx",
    "blendshape": "blendshape.onnx",
    "blendshape_rollout": "blendshape_rollout.onnx",
    "blendshape_frame": "blendshape_frame.onnx",
    **{f"adapt_{c}": f"adapt_{c}.onnx" for c in SECONDARIES},
}


def _write_final(tmp: Path, config: dict, metrics: dict) -> None:
    atomic_write_text(tmp / "config.json", json.dumps(config, indent=1, sort_keys=True) + "\n")
    atomic_write_text(tmp / "metrics.json", json.dumps(metrics, indent=1, sort_keys=True) + "\n")


def train(
    out: str | Path,
    cfg: TrainConfig = TrainConfig(),
    progress: Progress | None = None,
    log: Callable[[str], None] = print,
) -> dict:
    """Build the databases and networks; write the models folder ``out``; return metrics.

    ``progress`` (:mod:`emostudy.progress`) shows the long loops.
    """
    metrics: dict = {"config": cfg.record()}
    files = {**FILES, "transfer": f"transfer_{cfg.transfer_loss}.onnx"}
    with atomic_directory(out) as tmp:
        run = Run(
            tmp,
            cfg,
            progress,
            log,
            files,
            metrics,
            {
                "schema": "emostudy.models/1",
                "primary": PRIMARY,
                "secondaries": list(SECONDARIES),
                "keyframe_fps": cfg.keyframe_fps,
                "history": cfg.history,
                "files": files,
                "features": {},
            },
        )
        hs = human_set(run)  # 1
        ced, c_img = {}, {}  # 2
        for cid in (PRIMARY, *SECONDARIES):
            ced[cid], c_img[cid] = ced_set(cid, cfg.ced_size, cfg.seed, cfg.workers, progress)
        c_test = split(cfg.ced_size, cfg.test_fraction)
        c_probs = expression_classifier(run, hs, ced, c_img, c_test)  # 3
        h_probs = human_classifiers(run, hs, c_probs, c_test)
        h_z, c_z = feature_spaces(run, hs, ced)
        transfer(run, hs, h_probs, h_z, ced[PRIMARY], c_probs[PRIMARY], c_z[PRIMARY])  # 4
        adaptation(run, ced, c_probs, c_z, c_test)  # 5
        metrics["databases"] = {
            "HED": {"images": len(hs.hed), "identities": len(set(hs.hed.identity))},
            "CED-3D": {c: len(ced[c]) for c in ced},
        }
        blendshape_networks(run, blendshape_data(run))  # 6
        observer(run)  # 7
        _write_final(tmp, {**run.config, "train": metrics["config"]}, metrics)
    return metrics


def retrain_blendshape(
    out: str | Path,
    cfg: TrainConfig = TrainConfig(),
    progress: Progress | None = None,
    log: Callable[[str], None] = print,
) -> dict:
    """Step 6 alone, on an existing models folder ``out``: CBD and CCVD again (CCVD from the
    folder's own Interpolation), then the blendshape networks; the folder's other files
    are kept as they are. Returns the folder's updated metrics."""
    out = Path(out)
    for f in ("config.json", "metrics.json"):
        if not (out / f).is_file():
            raise FileNotFoundError(f"{out / f}: not a models folder (run emostudy train)")
    metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    config = json.loads((out / "config.json").read_text(encoding="utf-8"))
    with atomic_directory(out) as tmp:
        for path in out.iterdir():
            if path.is_file():
                shutil.copy2(path, tmp / path.name)
        run = Run(tmp, cfg, progress, log, config["files"], metrics, config)
        blendshape_networks(run, blendshape_data(run))
        config["train"] = {**config.get("train", {}), **cfg.record()}
        metrics["config"] = config["train"]
        _write_final(tmp, config, metrics)
    return metrics
