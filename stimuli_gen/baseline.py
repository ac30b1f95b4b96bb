"""The baseline: a Faceware-style correspondence mapping from ARKit-52 to a character's rig.

What a retargeter does with a character setup: the artist poses the character once per
tracked shape (its 52 ARKit setup poses, ``poses.json``), and every frame becomes the
neutral pose plus the weighted sum of those poses' offsets, clamped to the controllers'
ranges. It is linear in the weights and knows nothing of emotion: that is the point of
comparison in the paper (its "Faceware" condition).

``CorrespondenceMap`` follows scikit-learn's fit/transform shape so that it can be swapped
with the learned solutions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from stimuli_gen.arkit import ARKIT_52
from stimuli_gen.rig import Rig

__all__ = ["CorrespondenceMap"]


@dataclass
class CorrespondenceMap:
    """ARKit-52 weights → controller values: ``neutral + W @ (poses - neutral)``, clamped."""

    rig: Rig
    matrix: np.ndarray = field(default=None, repr=False)    # 52 × C offsets
    neutral: np.ndarray = field(default=None, repr=False)   # C

    def fit(self, setup_poses: dict[str, dict[str, float]],
            neutral: dict[str, float] | None = None) -> CorrespondenceMap:
        """Fit to one setup pose per ARKit shape (the least-squares map of one-hot inputs to
        those poses is the poses' offsets themselves). Shapes without a pose map to 0."""
        missing = [n for n in setup_poses if n not in ARKIT_52]
        if missing:
            raise ValueError(f"setup poses for unknown ARKit shapes {missing[:5]}")
        self.neutral = self.rig.vector(neutral or {})
        self.matrix = np.stack([self.rig.vector(setup_poses.get(n, {})) - self.neutral
                                if n in setup_poses else np.zeros(len(self.rig.names))
                                for n in ARKIT_52])
        return self

    def transform(self, weights: np.ndarray) -> np.ndarray:
        """T × 52 (or 52) ARKit weights → T × C (or C) controller values."""
        if self.matrix is None:
            raise RuntimeError("fit() first")
        w = np.asarray(weights, dtype=np.float64)
        if w.shape[-1] != len(ARKIT_52):
            raise ValueError(f"expected 52 ARKit weights per frame, got {w.shape[-1]}")
        return np.clip(self.neutral + w @ self.matrix, self.rig.lower, self.rig.upper)
