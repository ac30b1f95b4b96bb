"""The baseline: a Faceware-style correspondence mapping from ARKit-52 to a character's rig.

What a retargeter does with a character setup: the artist poses the character once per
tracked shape (its 52 ARKit setup poses, ``poses.json``), and every frame becomes the
neutral pose plus the weighted sum of those poses' offsets, clamped to the controllers'
ranges. It is linear in the weights and knows nothing of emotion: that is the point of
comparison in the paper (its "Faceware" condition).

``CorrespondenceMap`` follows scikit-learn's fit/transform shape; ``Baseline`` is the
method (one map per character) with the interface of the others.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from stimuli_gen.characters.rig import Rig
from stimuli_gen.humans.arkit import ARKIT_52, BlendshapeTrack
from stimuli_gen.methods.base import OUTPUT_FPS, Frame, Method, Take

__all__ = ["CorrespondenceMap", "Baseline"]


@dataclass
class CorrespondenceMap:
    """ARKit-52 weights → controller values: ``neutral + W @ (poses - neutral)``, clamped."""

    rig: Rig
    matrix: np.ndarray | None = field(default=None, repr=False)  # 52 × C offsets
    neutral: np.ndarray | None = field(default=None, repr=False)  # C

    def fit(
        self, setup_poses: dict[str, dict[str, float]], neutral: dict[str, float] | None = None
    ) -> CorrespondenceMap:
        """Fit to one setup pose per ARKit shape (the least-squares map of one-hot inputs to
        those poses is the poses' offsets themselves). Shapes without a pose map to 0."""
        missing = [n for n in setup_poses if n not in ARKIT_52]
        if missing:
            raise ValueError(f"setup poses for unknown ARKit shapes {missing[:5]}")
        self.neutral = self.rig.vector(neutral or {})
        self.matrix = np.stack(
            [
                self.rig.vector(setup_poses.get(n, {})) - self.neutral
                if n in setup_poses
                else np.zeros(len(self.rig.names))
                for n in ARKIT_52
            ]
        )
        return self

    def transform(self, weights: np.ndarray) -> np.ndarray:
        """T × 52 (or 52) ARKit weights → T × C (or C) controller values."""
        if self.matrix is None or self.neutral is None:
            raise RuntimeError("fit() first")
        w = np.asarray(weights, dtype=np.float64)
        if w.shape[-1] != len(ARKIT_52):
            raise ValueError(f"expected 52 ARKit weights per frame, got {w.shape[-1]}")
        return np.clip(self.neutral + w @ self.matrix, self.rig.lower, self.rig.upper)


class Baseline(Method):
    """Correspondence mapping per character, at the output rate. It reads only the weights,
    and needs no trained network (``models`` may be ``None`` when ``characters`` are given)."""

    name = "baseline"

    def __init__(self, models=None, characters=None, fps: float = OUTPUT_FPS):
        from stimuli_gen.characters.assets_io import character

        if characters is None:
            if models is None:
                raise ValueError("Baseline needs the characters to drive (or the models)")
            characters = [models.primary, *models.secondaries]
        self.models, self.characters, self.fps = models, list(characters), fps
        self.maps = {}
        for cid in self.characters:
            ch = character(cid)
            self.maps[cid] = CorrespondenceMap(ch.rig).fit(ch.arkit_poses)

    def step(self, frame: Frame) -> dict[str, np.ndarray]:
        return {cid: m.transform(frame.weights) for cid, m in self.maps.items()}

    def run(self, take: Take) -> dict[str, np.ndarray]:
        w = BlendshapeTrack(take.weights, take.fps).resample(self.fps).weights
        return {cid: m.transform(w) for cid, m in self.maps.items()}
