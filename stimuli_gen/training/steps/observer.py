"""Step 7. The observer classifier for ``stimuli check`` and ``stimuli metrics``: another
seed, other samples, characters only, never used to make stimuli. ``train --character``
fine-tunes it on an imported character's renders with the same sets."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from emostudy.progress import Progress
from stimuli_gen.training.steps.character_sets import ced_set
from stimuli_gen.training.steps.run import PRIMARY, SECONDARIES, Run

__all__ = ["observer", "observer_set", "observer_metrics"]


def observer_set(
    cids: tuple[str, ...],
    n_per_character: int,
    seed: int,
    test_fraction: float,
    workers: int | None = None,
    progress: Progress | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Renders of ``cids`` (another seed than CED's), their labels and a test mask."""
    img, lab = [], []
    for c in cids:
        db, images = ced_set(
            c, n_per_character, seed + 1000, workers, progress, "render observer set"
        )
        img.append(images)
        lab.append(db.labels)
    images, labels = np.concatenate(img), np.concatenate(lab)
    test = np.random.default_rng(seed).random(len(labels)) < test_fraction
    return images, labels, test


def observer_metrics(path: Path, images: np.ndarray, labels: np.ndarray, test: np.ndarray) -> dict:
    """The trained observer's accuracy on the held-out renders."""
    from stimuli_gen.methods.networks import ExpressionClassifier

    probs, _ = ExpressionClassifier(path)(images[test])
    return {
        "test_accuracy": float(np.mean(probs.argmax(1) == labels[test])),
        "images": int(len(labels)),
    }


def observer(run: Run) -> None:
    """The observer of our four characters, trained from scratch."""
    from stimuli_gen.training.classifier import export_onnx, train_observer

    cfg = run.cfg
    img, lab, test = observer_set(
        (PRIMARY, *SECONDARIES),
        cfg.observer_per_character,
        cfg.seed,
        cfg.test_fraction,
        cfg.workers,
        run.progress,
    )
    net = train_observer(
        img[~test], lab[~test], seed=cfg.seed + 1, epochs=cfg.observer_epochs, progress=run.progress
    )
    export_onnx(net, run.path("observer"))
    run.metrics["observer"] = observer_metrics(run.path("observer"), img, lab, test)
