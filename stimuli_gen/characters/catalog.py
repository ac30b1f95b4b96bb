"""The four characters and four human actors, from ``assets/characters.yaml`` and
``assets/expressions.yaml``.

A :class:`Character` is a mesh (``face.build_face``), a rig of its own controllers
(``rig.Rig``) and its poses in those controllers: the seven emotions' key poses and the 52
ARKit setup poses. The poses are solved once from the shape-space expressions (bounded
least squares through the rig's curves) and stored with the built character
(``emostudy characters build``). A human :class:`Actor` has no rig: the ARKit weights
drive its shapes through the ``arkit`` table, linearly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from stimuli_gen.characters.face import JOINTS, SHAPES, FaceParams, build_face
from stimuli_gen.characters.mesh import Mesh
from stimuli_gen.characters.rig import Controller, Corrective, Driver, Rig
from stimuli_gen.humans.arkit import ARKIT_52

__all__ = [
    "ASSETS",
    "Character",
    "Actor",
    "character_specs",
    "expressions",
    "build_character",
    "load_actor",
    "shape_pose",
    "solve_pose",
    "face_params",
    "prototype_weights",
    "CHARACTER_IDS",
    "ACTOR_IDS",
]

ASSETS = Path(__file__).resolve().parent / "assets"
CHARACTER_IDS = ("nova", "tess", "bruno", "kip")
ACTOR_IDS = ("01", "02", "03", "04")


@cache
def _yaml(name: str) -> dict:
    return yaml.safe_load((ASSETS / name).read_text(encoding="utf-8"))


def character_specs() -> dict:
    return _yaml("characters.yaml")


def expressions() -> dict:
    return _yaml("expressions.yaml")


def _sides(name: str) -> list[str]:
    return [name[:-2] + "_L", name[:-2] + "_R"] if name.endswith("_B") else [name]


def shape_pose(spec: dict[str, float]) -> tuple[dict[str, float], dict[str, float]]:
    """(target weights, joint angles) of a shape-space expression (``_B`` = both sides)."""
    targets: dict[str, float] = {}
    joints: dict[str, float] = {}
    for name, value in spec.items():
        for n in _sides(name):
            if n in JOINTS:
                joints[n] = joints.get(n, 0.0) + float(value)
            elif n in SHAPES:
                targets[n] = targets.get(n, 0.0) + float(value)
            else:
                raise KeyError(f"unknown shape {n!r} (see stimuli_gen/characters/face.py)")
    return targets, joints


def face_params(spec: dict) -> FaceParams:
    fields: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in spec.items()}
    return FaceParams(**fields)


def _rig(cid: str, spec: dict) -> Rig:
    controllers, drivers = [], []
    for name, c in spec["rig"].items():
        lo, hi = c["range"]
        controllers.append(Controller(name, float(lo), float(hi), 0.0))
        for shape, curve in c["drives"].items():
            for s in _sides(shape):
                drivers.append(Driver(name, s, tuple((float(x), float(y)) for x, y in curve)))
    correctives = [Corrective((a, b), s, float(g)) for a, b, s, g in spec.get("correctives", [])]
    return Rig(cid, controllers, drivers, correctives, JOINTS)


def _shape_vector(targets: dict, joints: dict) -> np.ndarray:
    return np.array([targets.get(s, 0.0) for s in SHAPES] + [joints.get(j, 0.0) for j in JOINTS])


def solve_pose(rig: Rig, spec: dict[str, float]) -> dict[str, float]:
    """The controller values whose shapes come closest to a shape-space expression."""
    from scipy.optimize import least_squares

    want = _shape_vector(*shape_pose(spec))
    scale = np.r_[np.ones(len(SHAPES)), np.full(len(JOINTS), 2.0)]  # radians weigh more

    def residual(x):
        return np.r_[
            (_shape_vector(*rig.evaluate(x)) - want) * scale,
            0.01 * x / np.maximum(rig.upper - rig.lower, 1e-9),
        ]

    x0 = np.clip(np.zeros(len(rig.names)), rig.lower, rig.upper)
    # Central differences: the curves kink at 0, where a one-sided step sees a flat side.
    res = least_squares(
        residual,
        x0,
        bounds=(rig.lower, rig.upper + 1e-12),
        diff_step=1e-3,
        jac="3-point",
        xtol=1e-10,
        ftol=1e-10,
        max_nfev=2000,
    )
    return {n: round(float(v), 4) for n, v in zip(rig.names, res.x, strict=True) if abs(v) > 1e-4}


@dataclass
class Character:
    id: str
    role: str
    sex: str
    params: FaceParams | None  # None for an imported character (no parametric face)
    mesh: Mesh
    rig: Rig
    key_poses: dict[str, dict[str, float]] = field(default_factory=dict)
    arkit_poses: dict[str, dict[str, float]] = field(default_factory=dict)
    visible: object = None  # stimuli_gen.characters.visibility.Visibility, from visible.json

    def pose(self, controls: dict[str, float] | np.ndarray) -> np.ndarray:
        return self.mesh.pose(*self.rig.evaluate(controls))

    def render(
        self,
        renderer,
        controls: dict[str, float] | np.ndarray,
        out: np.ndarray | None = None,
        layout: str = "rgb",
    ) -> np.ndarray:
        """This character posed by ``controls``, as ``renderer`` draws it (only the
        triangles its camera can see, when ``visible`` was computed for that camera), into
        ``out`` when given, in ``layout`` (:meth:`Renderer.render`)."""
        return renderer.render(
            self.pose(controls),
            self.mesh.colors,
            self.mesh.faces,
            visible=self.visible,
            out=out,
            layout=layout,
        )


@dataclass
class Actor:
    id: str
    sex: str
    params: FaceParams
    mesh: Mesh

    def shapes(self, weights: np.ndarray) -> tuple[dict[str, float], dict[str, float]]:
        """Shapes for one frame of the 52 ARKit weights (the ``arkit`` table, summed)."""
        table = expressions()["arkit"]
        targets: dict[str, float] = {}
        joints: dict[str, float] = {}
        for name, w in zip(ARKIT_52, weights, strict=True):
            if w == 0:
                continue
            t, j = shape_pose(table[name])
            for k, v in t.items():
                targets[k] = targets.get(k, 0.0) + w * v
            for k, v in j.items():
                joints[k] = joints.get(k, 0.0) + w * v
        return {k: min(v, 1.0) for k, v in targets.items()}, joints

    def pose(self, weights: np.ndarray) -> np.ndarray:
        return self.mesh.pose(*self.shapes(weights))


def build_character(cid: str, solve: bool = True) -> Character:
    """Build a character from the authored data; ``solve`` its key and ARKit setup poses."""
    spec = character_specs()["characters"][cid]
    params = face_params(spec["face"])
    rig = _rig(cid, spec)
    ch = Character(cid, spec["role"], spec["sex"], params, build_face(params), rig)
    if solve:
        ex = expressions()
        ch.key_poses = {e: solve_pose(rig, s or {}) for e, s in ex["emotions"].items()}
        ch.arkit_poses = {a: solve_pose(rig, s or {}) for a, s in ex["arkit"].items()}
    return ch


def load_actor(aid: str) -> Actor:
    spec = character_specs()["actors"][aid]
    params = face_params(spec["face"])
    return Actor(aid, spec["sex"], params, build_face(params))


def prototype_weights(emotion: str, intensity: float = 1.0) -> np.ndarray:
    """The 52 ARKit weights of an emotion's FACS prototype at ``intensity`` (clamped to 1)."""
    ex = expressions()
    w = np.zeros(len(ARKIT_52))
    for au, strength in (ex["prototypes"][emotion] or {}).items():
        for name, v in ex["action_units"][au].items():
            w[ARKIT_52.index(name)] += intensity * strength * v
    return np.clip(w, 0.0, 1.0)
