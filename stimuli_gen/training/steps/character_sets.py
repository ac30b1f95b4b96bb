"""Step 2. CED-3D and CED-2D: labelled controller vectors of a character, their renders
and landmarks (``databases.ced3d``, ``snapshots.character_snapshots``)."""

from __future__ import annotations

import numpy as np

from emostudy.progress import Progress
from stimuli_gen.characters.assets_io import character
from stimuli_gen.render.snapshots import character_snapshots
from stimuli_gen.training.databases import ExpressionDB, ced3d

__all__ = ["ced_set"]


def ced_set(
    cid: str,
    size: int,
    seed: int,
    workers: int | None = None,
    progress: Progress | None = None,
    desc: str = "render CED-2D",
) -> tuple[ExpressionDB, np.ndarray]:
    """``size`` samples of character ``cid``: the database (with its renders' landmarks)
    and the renders (64² grey)."""
    db = ced3d(character(cid), size, seed=seed)
    img, pts = character_snapshots(cid, db.controls, workers, progress, f"{desc} {cid}")
    return ExpressionDB(cid, db.controls, db.labels, db.intensity, pts), img
