"""Solution 1, Interpolation (paper section 3).

At keyframes (``keyframe_fps``, the paper 3–4 fps), the human-face classifier's emotion
probabilities (``Models.human_reader``: real faces and our renders each have their own, on
the face framed as real faces are) and the nine normalised geometric features of the human
frame go through the 3D expression transfer network to the primary's controllers, and
through the multi-character adaptation networks to the secondaries'; linear inbetweens
fill the output rate (24 fps). A stream makes every frame a keyframe.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from emostudy.vocabulary import HUMAN
from stimuli_gen.methods.base import OUTPUT_FPS, Frame, Method, Take, output_frames

__all__ = ["Interpolation"]


class Interpolation(Method):
    """Keyframes through the networks, linear inbetweens."""

    name = "interpolation"
    reads = frozenset({"image", "landmarks"})

    def __init__(
        self, models, characters=None, fps: float = OUTPUT_FPS, keyframe_fps: float | None = None
    ):
        super().__init__(models, characters, fps)
        self.keyframe_fps = float(keyframe_fps or models.config["keyframe_fps"])
        self.human = models.space(HUMAN)
        self.transfer = models.session("transfer")
        self._tracked: Any = None  # the tracked-features space, made when first needed

    @classmethod
    def from_settings(cls, models, characters, settings) -> Interpolation:
        return cls(models, characters, fps=settings.fps, keyframe_fps=settings.keyframe_fps)

    def features(self, landmarks: np.ndarray, tracked: bool) -> np.ndarray:
        """The human features of K × 68 landmarks (the tracker's, or a render's)."""
        if not tracked:
            return self.human(landmarks)
        if self._tracked is None:
            self._tracked = self.models.tracked_space()
        return self._tracked(landmarks)

    def primary_controls(
        self, faces: np.ndarray, landmarks: np.ndarray, tracked: bool = False
    ) -> np.ndarray:
        """K keyframes (64² face inputs, 68 landmarks in the study frame, by the tracker
        or not) → K × M primary controllers."""
        probs, _ = self.models.human_reader(tracked)(faces)
        x = np.c_[probs, self.features(landmarks, tracked)]
        return self.models.clamp(self.models.primary, self.transfer(x))

    def keyframes(self, take: Take) -> np.ndarray:
        """Source frame indices of the keyframes: every 1/keyframe_fps s, and the last."""
        n = len(take.weights)
        times = np.arange(0, take.duration, 1 / self.keyframe_fps)
        idx = np.minimum(np.round(times * take.fps).astype(int), n - 1)
        return np.unique(np.r_[idx, n - 1])

    def step(self, frame: Frame) -> dict[str, np.ndarray]:
        if frame.image is None or frame.landmarks is None:
            raise ValueError("Interpolation reads each frame's picture and landmarks")
        primary = self.primary_controls(frame.image[None], frame.landmarks[None], frame.tracked)
        return {cid: c[0] for cid, c in self.models.adapt(primary, self.characters).items()}

    def run(self, take: Take) -> dict[str, np.ndarray]:
        idx = self.keyframes(take)
        key_controls = self.models.adapt(
            self.primary_controls(take.inputs(idx), take.landmarks[idx], take.tracked),
            self.characters,
        )
        t_key, t_out = idx / take.fps, output_frames(len(take.weights), take.fps, self.fps)
        return {
            cid: np.stack([np.interp(t_out, t_key, c[:, j]) for j in range(c.shape[1])], axis=1)
            for cid, c in key_controls.items()
        }
