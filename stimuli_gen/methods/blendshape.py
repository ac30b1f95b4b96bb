"""Solution 2, Blendshape (paper section 4).

Every output frame, the ARKit weights (and, for a network trained with an input window,
those of earlier frames) and the primary's last three controller vectors go through the
blendshape adaptation network (autoregressive), then the adaptation networks to the
secondaries. ``run`` rolls a whole take out in one
ONNX Scan; ``step`` is the same network one frame at a time, with its history carried
between calls.
"""

from __future__ import annotations

import numpy as np

from stimuli_gen.humans.arkit import GAZE, BlendshapeTrack
from stimuli_gen.methods.base import OUTPUT_FPS, Frame, Method, Take

__all__ = ["Blendshape"]


class Blendshape(Method):
    """The autoregressive blendshape adaptation network at the output rate.

    ``history=False`` is the frame-by-frame variant (no fed-back controllers), the
    comparison of the paper's ablation.
    """

    name = "blendshape"

    def __init__(self, models, characters=None, fps: float = OUTPUT_FPS,
                 history: bool = True):
        super().__init__(models, characters, fps)
        self.n_history = int(models.config["history"]) if history else 0
        # Earlier ARKit frames it also sees (0 in models trained before it had them).
        self.window = int(models.config.get("input_window", 0)) if history else 0
        # With history: the whole rollout is one ONNX Scan (one call per take).
        self.net = models.session("blendshape_rollout" if history else "blendshape_frame")
        # Networks trained without gaze read it as 0 (models trained before: with it).
        self.gaze_input = bool(models.config.get("gaze_input", True))
        self.start()

    def _inputs(self, weights: np.ndarray, dtype=np.float32) -> np.ndarray:
        """The weights as the network was trained to read them (a copy)."""
        x = np.array(weights, dtype=dtype)
        if not self.gaze_input:
            x[..., list(GAZE)] = 0.0
        return x

    def primary_controls(self, weights: np.ndarray) -> np.ndarray:
        """T × 52 weights (at the output rate) → T × M primary controllers; each frame is
        fed the network's own last ``history`` outputs (neutral before the start)."""
        weights = self._inputs(weights)
        if not len(weights):
            return np.empty((0, len(self.models.rig(self.models.primary).names)))
        y = self.net.run(weights)["y"]
        return self.models.clamp(self.models.primary, y)

    def start(self) -> None:
        """The history before the first frame: neutral, newest first (the earlier inputs
        are the first frame's, set when it comes)."""
        self.past = [self.models.rig(self.models.primary).vector({})] * self.n_history
        self.past_inputs = None

    def primary_step(self, weights: np.ndarray) -> np.ndarray:
        """One frame (52 weights) through the single-step network → the primary's
        controllers; the history moves on by one frame."""
        weights = self._inputs(weights, np.float64)      # a copy: kept as history
        if self.past_inputs is None:
            self.past_inputs = [weights] * self.window
        x = np.concatenate([weights, *self.past_inputs, *self.past])[None]
        session = self.models.session("blendshape" if self.n_history else "blendshape_frame")
        c = self.models.clamp(self.models.primary, session(x)[0])
        self.past = [c, *self.past[:-1]] if self.n_history else []
        self.past_inputs = [weights, *self.past_inputs[:-1]] if self.window else []
        return c

    def primary_controls_stepwise(self, weights: np.ndarray) -> np.ndarray:
        """The same rollout one ``primary_step`` at a time (the reference the Scan graph is
        checked against, and the benchmark's alternative)."""
        self.start()
        out = [self.primary_step(w) for w in weights]
        return np.stack(out) if out else np.empty((0, len(self.models.rig(
            self.models.primary).names)))

    def step(self, frame: Frame) -> dict[str, np.ndarray]:
        primary = self.primary_step(frame.weights)
        return {cid: c[0] for cid, c in self.models.adapt(primary[None],
                                                          self.characters).items()}

    def run(self, take: Take) -> dict[str, np.ndarray]:
        w = BlendshapeTrack(take.weights, take.fps).resample(self.fps).weights
        return self.models.adapt(self.primary_controls(w), self.characters)
