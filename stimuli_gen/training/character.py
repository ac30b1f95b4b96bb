"""``emostudy train --character ID``: what the two solutions need for an imported character.

The full training (``train.py``) makes the networks every character shares; an imported
character needs only its own part, in minutes:

1. CED-3D and CED-2D of the character and of the models' primary (step 2 of the full
   training, :mod:`stimuli_gen.training.steps`).
2. The models' expression classifier fine-tuned on both CED-2D sets (the paper fine-tunes
   on CED-2D so that the classifier reads the characters): its probabilities and the
   geometric features pair each primary sample with the character's by the two-step
   filter.
3. The adaptation network primary → character on those pairs (as step 5 of the full
   training).
4. An observer for ``stimuli check``: the models' observer fine-tuned on other renders of
   the character (another seed), so that the reader of its stimuli had no part in making
   them.

Everything goes to ``<library>/<id>/models/`` (``config.json``, ``metrics.json``,
``adapt.onnx``, ``classifier.onnx``, ``observer.onnx``), whole or not at all.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from emostudy.atomic import atomic_directory, atomic_write_text
from emostudy.errors import InputError
from emostudy.progress import Progress
from stimuli_gen.methods.models import MODELS_DIR, Models
from stimuli_gen.training.train import TrainConfig

__all__ = ["train_character", "CHARACTER", "SMALL_CHARACTER"]


# The full training's settings where they mean the same; smaller databases (one character,
# not four) and only the fine-tuning epochs of the classifier (``classifier_epochs[1]``).
CHARACTER = TrainConfig(
    ced_size=3000, classifier_epochs=(0, 3), observer_per_character=1500, observer_epochs=3
)
# For the tests: the same steps, small.
SMALL_CHARACTER = TrainConfig(
    ced_size=350,
    classifier_epochs=(0, 1),
    observer_per_character=210,
    observer_epochs=1,
    top_k=10,
    adapt_epochs=4,
)
_USED = (
    "seed",
    "ced_size",
    "test_fraction",
    "classifier_epochs",
    "observer_per_character",
    "observer_epochs",
    "top_k",
    "adapt_hidden",
    "adapt_epochs",
)


def train_character(
    cid: str,
    models: str | Path = MODELS_DIR,
    cfg: TrainConfig = CHARACTER,
    progress: Progress | None = None,
    log: Callable[[str], None] = print,
) -> dict:
    """Train ``cid``'s networks (see the module docstring); returns its metrics."""
    from stimuli_gen.characters.library import find_character
    from stimuli_gen.methods.features import FeatureSpace
    from stimuli_gen.methods.networks import ExpressionClassifier
    from stimuli_gen.training.classifier import export_onnx, finetune, load_onnx
    from stimuli_gen.training.steps.adaptation import adaptation_job, adaptation_metrics
    from stimuli_gen.training.steps.character_sets import ced_set
    from stimuli_gen.training.steps.classifiers import neutral_landmarks
    from stimuli_gen.training.steps.observer import observer_metrics, observer_set
    from stimuli_gen.training.steps.run import fit, split

    folder = find_character(cid)
    if folder is None:
        raise InputError(
            f"{cid!r} is not an imported character of the library in use "
            "(emostudy characters import … --library DIR, then --library DIR)"
        )
    base = Models(models)
    primary = base.primary
    test = split(cfg.ced_size, cfg.test_fraction)
    record = cfg.record()
    metrics: dict = {"config": {k: record[k] for k in _USED}, "character": cid, "primary": primary}
    with atomic_directory(folder / "models") as tmp:
        # 1. The databases (step 2 of the full training).
        dbs, imgs = {}, {}
        for who in (primary, cid):
            dbs[who], imgs[who] = ced_set(who, cfg.ced_size, cfg.seed, cfg.workers, progress)
        # 2. The classifier, fine-tuned on both; its readings of both (step 3a).
        net = load_onnx(base.folder / base.config["files"]["classifier"])
        x = np.concatenate([imgs[primary][~test], imgs[cid][~test]])
        y = np.concatenate([dbs[primary].labels[~test], dbs[cid].labels[~test]])
        before = ExpressionClassifier(base.folder / base.config["files"]["classifier"])(
            imgs[cid][test]
        )[0]
        losses = finetune(
            net,
            x,
            y,
            cfg.seed,
            cfg.classifier_epochs[1],
            progress=progress,
            desc=f"classifier: fine-tune on CED-2D {cid}",
        )
        export_onnx(net, tmp / "classifier.onnx")
        clf = ExpressionClassifier(tmp / "classifier.onnx")
        probs = {w: clf(imgs[w])[0] for w in (primary, cid)}
        metrics["classifier"] = {
            "losses": losses,
            "test_accuracy": float(np.mean(probs[cid][test].argmax(1) == dbs[cid].labels[test])),
            "test_accuracy_before_finetune": float(
                np.mean(before.argmax(1) == dbs[cid].labels[test])
            ),
            "primary_test_accuracy": float(
                np.mean(probs[primary][test].argmax(1) == dbs[primary].labels[test])
            ),
        }
        log(
            f"{cid}: classifier test accuracy {metrics['classifier']['test_accuracy']:.3f} "
            f"(before fine-tuning {metrics['classifier']['test_accuracy_before_finetune']:.3f})"
        )
        # 3. Pairs and the adaptation network (step 5).
        space = FeatureSpace.fit(dbs[cid].points, neutral_landmarks(cid)[None])
        z = {primary: base.space(primary)(dbs[primary].points), cid: space(dbs[cid].points)}
        job, pairs = adaptation_job(
            dbs[primary],
            probs[primary],
            z[primary],
            dbs[cid],
            probs[cid],
            z[cid],
            test,
            cfg.top_k,
            cfg.adapt_hidden,
            cfg.adapt_epochs,
            cfg.seed,
        )
        mlp = fit(job)
        mlp.to_onnx(tmp / "adapt.onnx", f"adapt_{cid}")
        metrics["matching_primary_character"], metrics["adaptation"] = adaptation_metrics(
            mlp,
            dbs[primary],
            probs[primary],
            z[primary],
            dbs[cid],
            probs[cid],
            z[cid],
            pairs,
            test,
            cfg.top_k,
        )
        log(
            f"{cid}: pairs agree on the emotion "
            f"{metrics['matching_primary_character']['emotion_agreement']:.3f}; adaptation "
            f"test error {metrics['adaptation']}"
        )
        # 4. The observer, fine-tuned from the models' own (step 7).
        o_img, o_lab, o_test = observer_set(
            (cid,), cfg.observer_per_character, cfg.seed, cfg.test_fraction, cfg.workers, progress
        )
        obs = load_onnx(base.folder / base.config["files"]["observer"])
        finetune(
            obs,
            o_img[~o_test],
            o_lab[~o_test],
            cfg.seed + 1,
            cfg.observer_epochs,
            lr=1e-3,
            progress=progress,
            desc=f"observer: {cid}",
        )
        export_onnx(obs, tmp / "observer.onnx")
        metrics["observer"] = observer_metrics(tmp / "observer.onnx", o_img, o_lab, o_test)
        log(f"{cid}: observer test accuracy {metrics['observer']['test_accuracy']:.3f}")
        digest = hashlib.sha256((base.folder / "config.json").read_bytes()).hexdigest()
        atomic_write_text(
            tmp / "config.json",
            json.dumps(
                {
                    "schema": "emostudy.character-models/1",
                    "character": cid,
                    "primary": primary,
                    "models_config_sha256": digest,
                    "features": space.to_dict(),
                    "files": {
                        "adapt": "adapt.onnx",
                        "classifier": "classifier.onnx",
                        "observer": "observer.onnx",
                    },
                    "train": metrics["config"],
                },
                indent=1,
                sort_keys=True,
            )
            + "\n",
        )
        atomic_write_text(
            tmp / "metrics.json", json.dumps(metrics, indent=1, sort_keys=True) + "\n"
        )
    return metrics
