"""The trained networks and their configuration (``stimuli_gen/models``, by ``emostudy train``)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from functools import cached_property
from pathlib import Path

import numpy as np

from emostudy.errors import InputError
from emostudy.vocabulary import HUMAN
from stimuli_gen.methods.features import FeatureSpace, TrackedFeatures
from stimuli_gen.methods.networks import ExpressionClassifier, OnnxModel

__all__ = ["Models", "MODELS_DIR"]

MODELS_DIR = Path(__file__).resolve().parents[1] / "models"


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
            from stimuli_gen.characters.assets_io import character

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

    def tracked_space(self) -> TrackedFeatures:
        """The human features of tracked faces (real video, photos, the live camera)."""
        m = self.config["features"].get("human_tracked_map")
        if m is None:
            raise FileNotFoundError(
                f"{self.folder}: the models have no map for tracked "
                "faces' features; run `emostudy train`"
            )
        return TrackedFeatures(self.space(HUMAN), np.asarray(m, dtype=np.float64))

    @cached_property
    def classifier(self) -> ExpressionClassifier:
        """The character classifier (CED-2D): characters' renders → (probs, embedding)."""
        return ExpressionClassifier(self.folder / self.config["files"]["classifier"])

    @cached_property
    def human_classifier(self) -> ExpressionClassifier:
        """The human-face classifier for real faces (trained on real faces, fine-tuned on
        HED): face inputs (``snapshots.face_input``) → (probs, embedding)."""
        return self._human_classifier("human_classifier", "human_classifier.onnx")

    @cached_property
    def rendered_human_classifier(self) -> ExpressionClassifier:
        """The same network fine-tuned for our rendered human faces (recordings, a Live
        Link Face CSV rendered on an actor), read from 512² renders."""
        return self._human_classifier("rendered_human_classifier", "human_classifier_renders.onnx")

    def human_reader(self, tracked: bool) -> ExpressionClassifier:
        """The human-face classifier for a take: real faces (tracked) or our renders."""
        return self.human_classifier if tracked else self.rendered_human_classifier

    def _human_classifier(self, key: str, default: str) -> ExpressionClassifier:
        name = self.config["files"].get(key)
        if name is None or not (self.folder / name).is_file():
            raise FileNotFoundError(
                f"{self.folder}: no {key.replace('_', ' ')} ({default}); run `emostudy train`"
            )
        return ExpressionClassifier(self.folder / name)

    def clamp(self, cid: str, controls: np.ndarray) -> np.ndarray:
        rig = self.rig(cid)
        return np.clip(np.asarray(controls, dtype=np.float64), rig.lower, rig.upper)

    def adapt(
        self, primary_controls: np.ndarray, characters: Sequence[str] | None = None
    ) -> dict[str, np.ndarray]:
        """Each character's controllers for T × M primary controllers (clamped), through the
        multi-character adaptation networks (default: the primary and every secondary)."""
        out = {}
        for cid in characters or [self.primary, *self.secondaries]:
            if cid == self.primary:
                out[cid] = primary_controls
            elif cid in self.secondaries:
                out[cid] = self.clamp(cid, self.session(f"adapt_{cid}")(primary_controls))
            else:
                out[cid] = self.clamp(cid, self.imported_adapt(cid)(primary_controls))
        return out

    def imported_adapt(self, cid: str) -> OnnxModel:
        """The adaptation network of an imported character (its library's ``models/``,
        from ``emostudy train --character``)."""
        key = f"imported:{cid}"
        if key not in self._sessions:
            from stimuli_gen.characters.library import character_models, find_character

            folder = character_models(cid)
            if folder is None:
                known = ", ".join([self.primary, *self.secondaries])
                raise InputError(
                    f"unknown character {cid!r} (the models drive {known})"
                    if find_character(cid) is None
                    else f"{cid}: imported but not trained; run `emostudy train --character {cid} "
                    "--library <its library>` (the baseline needs no training)"
                )
            config = json.loads((folder / "config.json").read_text(encoding="utf-8"))
            if config.get("primary") != self.primary:
                raise InputError(
                    f"{folder}: trained from primary {config.get('primary')!r}, "
                    f"these models' primary is {self.primary!r}; train again"
                )
            self._sessions[key] = OnnxModel(folder / config["files"]["adapt"])
        return self._sessions[key]
