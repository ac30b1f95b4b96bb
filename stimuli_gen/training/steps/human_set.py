"""Step 1. HED: labelled human expressions of generated identities, rendered small."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stimuli_gen.humans.identities import HED_IDENTITIES, HumanSet, hed_samples
from stimuli_gen.render.snapshots import human_snapshots
from stimuli_gen.training.steps.run import Run

__all__ = ["HEDImages", "human_set"]


@dataclass(frozen=True)
class HEDImages:
    """HED's samples (``hed``), their 64² images, their
    landmarks (512² frame), their 64² face inputs, and the held-out identities' rows."""

    hed: HumanSet
    images: np.ndarray
    points: np.ndarray
    faces: np.ndarray
    test: np.ndarray


def human_set(run: Run) -> HEDImages:
    cfg = run.cfg
    hed = hed_samples(cfg.hed_per_class, seed=cfg.seed)
    img, pts, faces = human_snapshots(
        hed.identity,
        hed.weights,
        hed.head,
        cfg.workers,
        run.progress,
        "render human set",
        faces=True,
    )
    test = np.isin(hed.identity, HED_IDENTITIES[-2:])
    run.log(
        f"HED: {len(hed)} images of {len(set(hed.identity))} identities "
        f"({int(test.sum())} held out)"
    )
    return HEDImages(hed, img, pts, faces, test)
