"""Solution 2, Blendshape (paper section 4).

Every output frame, the ARKit weights and the primary's last three controller vectors go
through the blendshape adaptation network (autoregressive), then the adaptation networks to
the secondaries. ``run`` rolls a whole take out in one ONNX Scan; ``step`` is the same
network one frame at a time, with its history carried between calls.
"""

from __future__ import annotations

import numpy as np

from emostudy.errors import InputError
from stimuli_gen.humans.arkit import BlendshapeTrack
from stimuli_gen.methods.base import OUTPUT_FPS, Frame, Method, Take

__all__ = ["Blendshape"]


class Blendshape(Method):
    """The autoregressive blendshape adaptation network at the output rate.

    ``history=False`` is the frame-by-frame variant (no fed-back controllers), the
    comparison of the paper's ablation.
    """

    name = "blendshape"

    def __init__(self, models, characters=None, fps: float = OUTPUT_FPS, history: bool = True):
        super().__init__(models, characters, fps)
        self.n_history = int(models.config["history"]) if history else 0
        # Variants tried and not adopted (docs/decisions/0002): a models folder trained
        # with one is refused, not read as if it were not.
        if models.config.get("input_window", 0) or not models.config.get("gaze_input", True):
            raise InputError(
                f"{models.folder / 'config.json'}: trained with input_window or "
                "without gaze_input, which this version does not run"
            )
        # With history: the whole rollout is one ONNX Scan (one call per take).
        self.net = models.session("blendshape_rollout" if history else "blendshape_frame")
        self.start()

    def primary_controls(self, weights: np.ndarray) -> np.ndarray:
        """T × 52 weights (at the output rate) → T × M primary controllers; each frame is
        fed the network's own last ``history`` outputs (neutral before the start)."""
        weights = np.asarray(weights, dtype=np.float32)
        if not len(weights):
            return np.empty((0, len(self.models.rig(self.models.primary).names)))
        y = self.net.run(weights)["y"]
        return self.models.clamp(self.models.primary, y)

    def start(self) -> None:
        """The history before the first frame: neutral, newest first."""
        self.past = [self.models.rig(self.models.primary).vector({})] * self.n_history

    def primary_step(self, weights: np.ndarray) -> np.ndarray:
        """One frame (52 weights) through the single-step network → the primary's
        controllers; the history moves on by one frame."""
        x = np.concatenate([np.asarray(weights, np.float64), *self.past])[None]
        session = self.models.session("blendshape" if self.n_history else "blendshape_frame")
        c = self.models.clamp(self.models.primary, session(x)[0])
        self.past = [c, *self.past[:-1]] if self.n_history else []
        return c

    def primary_controls_stepwise(self, weights: np.ndarray) -> np.ndarray:
        """The same rollout one ``primary_step`` at a time (the reference the Scan graph is
        checked against, and the benchmark's alternative)."""
        self.start()
        out = [self.primary_step(w) for w in weights]
        return (
            np.stack(out) if out else np.empty((0, len(self.models.rig(self.models.primary).names)))
        )

    def step(self, frame: Frame) -> dict[str, np.ndarray]:
        primary = self.primary_step(frame.weights)
        return {cid: c[0] for cid, c in self.models.adapt(primary[None], self.characters).items()}

    def run(self, take: Take) -> dict[str, np.ndarray]:
        w = BlendshapeTrack(take.weights, take.fps).resample(self.fps).weights
        return self.models.adapt(self.primary_controls(w), self.characters)
