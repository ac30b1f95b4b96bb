"""The character expression databases of the paper (section 3.1): CED-3D and CED-2D.

CED-3D: labelled controller vectors of one character, around its seven key poses, with
variation and intensity: each sample is ``s × key pose`` (s, the intensity, uniform in
[0.25, 1.15]; neutral is the rest pose) plus Gaussian noise on a random third of the
expression controllers (SD 8 % of each range; none on gaze and head turns), clamped to the
ranges. Seeded.

CED-2D: the same samples' 68 landmarks as the study camera sees them (projected vertices:
no rendering needed) and the nine geometric features against the character's neutral face.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from emostudy.atomic import atomic_write_bytes
from emostudy.seeds import rng_for
from emostudy.vocabulary import EMOTIONS
from stimuli_gen.characters.catalog import Character
from stimuli_gen.characters.landmarks import landmark_vertices
from stimuli_gen.methods.features import geometric_features
from stimuli_gen.render.renderer import Camera

__all__ = ["ExpressionDB", "ced3d", "ced2d", "pose_controllers"]


@dataclass
class ExpressionDB:
    character: str
    controls: np.ndarray  # N × C, in the rig's controller order
    labels: np.ndarray  # N, index into EMOTIONS
    intensity: np.ndarray  # N, the scale of the key pose
    landmarks: np.ndarray | None = None  # N × 68 × 2 pixels (CED-2D)
    features: np.ndarray | None = None  # N × 9 (CED-2D)

    def __len__(self) -> int:
        return len(self.labels)

    @property
    def points(self) -> np.ndarray:
        """The CED-2D landmarks; a CED-3D database has none."""
        if self.landmarks is None:
            raise ValueError(f"{self.character}: this CED-3D database has no landmarks")
        return self.landmarks

    def save(self, path: str | Path) -> Path:
        buf = io.BytesIO()
        arrays: dict[str, Any] = {
            k: v for k, v in self.__dict__.items() if isinstance(v, np.ndarray)
        }
        np.savez(buf, character=np.array(self.character), **arrays)
        return atomic_write_bytes(path, buf.getvalue())

    @classmethod
    def load(cls, path: str | Path) -> ExpressionDB:
        with np.load(path) as z:
            return cls(
                str(z["character"]),
                z["controls"],
                z["labels"],
                z["intensity"],
                z.get("landmarks"),
                z.get("features"),
            )


POSE_SHAPES = (
    "eyeYaw_L",
    "eyeYaw_R",
    "eyePitch_L",
    "eyePitch_R",
    "headPitch",
    "headYaw",
    "headRoll",
)


def pose_controllers(rig) -> np.ndarray:
    """Indices of the controllers that only turn the eyes or the head."""
    drives: dict[str, set[str]] = {}
    for d in rig.drivers:
        drives.setdefault(d.controller, set()).add(d.shape)
    return np.array(
        [
            k
            for k, name in enumerate(rig.names)
            if drives.get(name) and drives[name] <= set(POSE_SHAPES)
        ],
        dtype=int,
    )


def ced3d(ch: Character, n: int = 10_000, seed: int = 0) -> ExpressionDB:
    """``n`` labelled controller vectors of ``ch`` (balanced over the seven emotions)."""
    rng = rng_for("ced3d", seed, ch.id)
    rig = ch.rig
    keys = np.stack([rig.vector(ch.key_poses[e]) for e in EMOTIONS])
    labels = np.arange(n) % len(EMOTIONS)
    rng.shuffle(labels)
    scale = rng.uniform(0.25, 1.15, n)
    scale[labels == 0] = 1.0
    span = rig.upper - rig.lower
    noise = rng.normal(0.0, 0.08, (n, len(rig.names))) * span
    noise *= rng.random((n, len(rig.names))) < 1 / 3
    # Gaze and head turns carry no expression: no noise there, or the networks would
    # learn to predict random turns.
    noise[:, pose_controllers(rig)] = 0.0
    controls = np.clip(keys[labels] * scale[:, None] + noise, rig.lower, rig.upper)
    return ExpressionDB(ch.id, controls, labels, scale)


def ced2d(db: ExpressionDB, ch: Character, camera: Camera | None = None) -> ExpressionDB:
    """CED-3D plus each sample's landmarks and geometric features."""
    camera = camera or Camera(512)
    lm = landmark_vertices(ch.mesh)
    ref = camera.project(ch.pose({})[lm])
    points = np.stack([camera.project(ch.pose(c)[lm]) for c in db.controls])
    return ExpressionDB(
        db.character, db.controls, db.labels, db.intensity, points, geometric_features(points, ref)
    )
