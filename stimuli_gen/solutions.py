"""The three ways of driving the characters from one human take (the study's ``method``).

- ``Baseline``: Faceware-style correspondence mapping of the ARKit weights (per character).
- ``Interpolation`` (paper section 3): at keyframes (``keyframe_fps``, the paper 3–4 fps),
  the classifier's emotion probabilities and the nine normalised geometric features of the
  human frame go through the 3D expression transfer network to the primary's controllers,
  and through the multi-character adaptation networks to the secondaries'; linear
  inbetweens fill the output rate (24 fps).
- ``Blendshape`` (section 4): every output frame, the ARKit weights and the primary's last
  three controller vectors go through the blendshape adaptation network (autoregressive),
  then the adaptation networks.

Each has ``run(take) -> {character id: T × C controller values}`` at ``fps`` (24) over the
take's duration, clamped to the rigs' ranges, so the build treats them alike. Networks run
in onnxruntime from a models folder (``stimuli_gen/models``, made by ``emostudy train``).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from stimuli_gen.arkit import BlendshapeTrack
from stimuli_gen.baseline import CorrespondenceMap
from stimuli_gen.features import FeatureSpace
from stimuli_gen.mlp import OnnxModel

__all__ = ["Take", "Models", "Baseline", "Interpolation", "Blendshape", "METHODS",
           "MODELS_DIR", "output_frames"]

MODELS_DIR = Path(__file__).resolve().parent / "models"
OUTPUT_FPS = 24.0


@dataclass
class Take:
    """One human recording as the solutions read it.

    ``inputs(indices)`` gives the classifier's 64² grey inputs of those source frames (from a
    decoded video, or rendered); ``landmarks`` are the 68 points per source frame.
    """

    weights: np.ndarray                          # T × 52 ARKit weights at ``fps``
    landmarks: np.ndarray                        # T × 68 × 2 pixels (512² frame)
    inputs: Callable[[np.ndarray], np.ndarray]   # frame indices → K × 64 × 64 uint8
    fps: float
    name: str = ""

    @property
    def duration(self) -> float:
        return len(self.weights) / self.fps


def output_frames(n_source: int, source_fps: float, fps: float = OUTPUT_FPS) -> np.ndarray:
    """Times (s) of the output frames of a take of ``n_source`` frames: 0, 1/fps, … up to
    its last frame (the grid ``BlendshapeTrack.resample`` uses)."""
    last = (n_source - 1) / source_fps
    return np.arange(int(np.floor(last * fps + 1e-9)) + 1) / fps


class Models:
    """The trained networks and their configuration, loaded lazily from ``folder``."""

    def __init__(self, folder: str | Path = MODELS_DIR):
        self.folder = Path(folder)
        path = self.folder / "config.json"
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no trained models; run `emostudy train`")
        self.config = json.loads(path.read_text(encoding="utf-8"))
        self._sessions: dict[str, OnnxModel] = {}
        self._rigs: dict = {}

    def rig(self, cid: str):
        """The character's rig (loaded once: the per-frame paths must not reread assets)."""
        if cid not in self._rigs:
            from stimuli_gen.assets_io import character

            self._rigs[cid] = character(cid).rig
        return self._rigs[cid]

    def session(self, name: str) -> OnnxModel:
        if name not in self._sessions:
            path = self.folder / self.config["files"][name]
            if not path.is_file():
                raise FileNotFoundError(f"{path}: missing model {name!r}; run `emostudy train`")
            self._sessions[name] = OnnxModel(path)
        return self._sessions[name]

    @property
    def primary(self) -> str:
        return self.config["primary"]

    @property
    def secondaries(self) -> list[str]:
        return list(self.config["secondaries"])

    def space(self, who: str) -> FeatureSpace:
        return FeatureSpace.from_dict(self.config["features"][who])

    @cached_property
    def classifier(self):
        from stimuli_gen.classifier import ExpressionClassifier

        return ExpressionClassifier(self.folder / self.config["files"]["classifier"])

    def adapt(self, primary_controls: np.ndarray) -> dict[str, np.ndarray]:
        """The secondaries' controllers for T × M primary controllers (clamped)."""
        out = {self.primary: primary_controls}
        for cid in self.secondaries:
            rig = self.rig(cid)
            y = self.session(f"adapt_{cid}")(primary_controls)
            out[cid] = np.clip(y.astype(np.float64), rig.lower, rig.upper)
        return out


class Baseline:
    """Correspondence mapping per character, at the output rate."""

    name = "baseline"

    def __init__(self, characters: list[str], fps: float = OUTPUT_FPS):
        from stimuli_gen.assets_io import character

        self.fps = fps
        self.maps = {}
        for cid in characters:
            ch = character(cid)
            self.maps[cid] = CorrespondenceMap(ch.rig).fit(ch.arkit_poses)

    def run(self, take: Take) -> dict[str, np.ndarray]:
        w = BlendshapeTrack(take.weights, take.fps).resample(self.fps).weights
        return {cid: m.transform(w) for cid, m in self.maps.items()}


class Interpolation:
    """Solution 1: keyframes through the networks, linear inbetweens."""

    name = "interpolation"

    def __init__(self, models: Models, keyframe_fps: float | None = None,
                 fps: float = OUTPUT_FPS):
        self.models = models
        self.keyframe_fps = float(keyframe_fps or models.config["keyframe_fps"])
        self.fps = fps
        self.human = models.space("human")
        self.transfer = models.session("transfer")

    def primary_controls(self, grey: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
        """K keyframes (64² grey inputs, 68 landmarks) → K × M primary controllers."""
        probs, _ = self.models.classifier(grey)
        x = np.c_[probs, self.human(landmarks)]
        rig = self.models.rig(self.models.primary)
        return np.clip(self.transfer(x).astype(np.float64), rig.lower, rig.upper)

    def keyframes(self, take: Take) -> np.ndarray:
        """Source frame indices of the keyframes: every 1/keyframe_fps s, and the last."""
        n = len(take.weights)
        times = np.arange(0, take.duration, 1 / self.keyframe_fps)
        idx = np.minimum(np.round(times * take.fps).astype(int), n - 1)
        return np.unique(np.r_[idx, n - 1])

    def run(self, take: Take) -> dict[str, np.ndarray]:
        idx = self.keyframes(take)
        key_controls = self.models.adapt(self.primary_controls(take.inputs(idx),
                                                               take.landmarks[idx]))
        t_key, t_out = idx / take.fps, output_frames(len(take.weights), take.fps, self.fps)
        return {cid: np.stack([np.interp(t_out, t_key, c[:, j]) for j in range(c.shape[1])],
                              axis=1) for cid, c in key_controls.items()}


class Blendshape:
    """Solution 2: the autoregressive blendshape adaptation network at the output rate."""

    name = "blendshape"

    def __init__(self, models: Models, fps: float = OUTPUT_FPS, history: bool = True):
        self.models = models
        self.fps = fps
        self.n_history = int(models.config["history"]) if history else 0
        # With history: the whole rollout is one ONNX Scan (one call per take).
        self.net = models.session("blendshape_rollout" if history else "blendshape_frame")

    def primary_controls(self, weights: np.ndarray) -> np.ndarray:
        """T × 52 weights (at the output rate) → T × M primary controllers; each frame is
        fed the network's own last ``history`` outputs (neutral before the start)."""
        rig = self.models.rig(self.models.primary)
        y = self.net.run(np.asarray(weights, dtype=np.float32))["y"]
        return np.clip(y.astype(np.float64), rig.lower, rig.upper)

    def start(self) -> list[np.ndarray]:
        """The history before the first frame (neutral), newest first."""
        return [self.models.rig(self.models.primary).vector({})] * self.n_history

    def step(self, weights: np.ndarray, past: list[np.ndarray]
             ) -> tuple[np.ndarray, list[np.ndarray]]:
        """One frame (52 weights) through the single-step network: (primary controllers,
        the history for the next frame). What ``emostudy live`` runs per frame."""
        rig = self.models.rig(self.models.primary)
        x = np.concatenate([weights, *past])[None]
        c = np.clip(self.models.session("blendshape")(x)[0].astype(np.float64), rig.lower,
                    rig.upper)
        return c, [c, *past[:-1]]

    def primary_controls_stepwise(self, weights: np.ndarray) -> np.ndarray:
        """The same rollout one frame at a time through the single-step network (the
        reference the Scan graph is checked against, and the benchmark's alternative)."""
        past = self.start()
        out = []
        for w in weights:
            c, past = self.step(w, past)
            out.append(c)
        return np.stack(out) if out else np.empty((0, len(past[0]) if past else 0))

    def run(self, take: Take) -> dict[str, np.ndarray]:
        w = BlendshapeTrack(take.weights, take.fps).resample(self.fps).weights
        return self.models.adapt(self.primary_controls(w))


METHODS = ("baseline", "interpolation", "blendshape")
