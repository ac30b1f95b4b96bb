"""A character rig: named controllers with ranges that drive the mesh's shapes.

Each *driver* maps one controller through a piecewise-linear curve onto one shape (a morph
target weight or a joint angle in radians); *correctives* add a product of two controllers
(e.g. a smile while the jaw is open). Target weights are clamped to [0, 1], controller values
to their range. The curves and clamps make the map from controllers to geometry nonlinear,
and each character has its own controllers, so that mapping one rig onto another is a real
learning problem (paper sections 3 and 4).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from emostudy.atomic import atomic_write_text
from emostudy.errors import InputError

__all__ = ["Controller", "Driver", "Corrective", "Rig", "RigError"]


class RigError(InputError):
    """A rig or a controller vector that does not fit."""


@dataclass(frozen=True)
class Controller:
    name: str
    min: float = 0.0
    max: float = 1.0
    default: float = 0.0


@dataclass(frozen=True)
class Driver:
    controller: str
    shape: str
    curve: tuple[tuple[float, float], ...]  # (controller value, shape value), x ascending


@dataclass(frozen=True)
class Corrective:
    controllers: tuple[str, str]
    shape: str
    gain: float


@dataclass
class Rig:
    character: str
    controllers: list[Controller]
    drivers: list[Driver]
    correctives: list[Corrective] = field(default_factory=list)
    joints: tuple[str, ...] = ()  # shapes that are joint angles, not weights

    def __post_init__(self) -> None:
        names = [c.name for c in self.controllers]
        if len(set(names)) != len(names):
            raise RigError(f"{self.character}: controller names repeat")
        known = set(names)
        for d in self.drivers:
            if d.controller not in known:
                raise RigError(f"{self.character}: driver of unknown controller {d.controller}")
            xs = [x for x, _ in d.curve]
            if len(xs) < 2 or xs != sorted(xs):
                raise RigError(
                    f"{self.character}: {d.controller}→{d.shape}: the curve needs "
                    "two or more points in ascending order"
                )
        for c in self.correctives:
            if not set(c.controllers) <= known:
                raise RigError(f"{self.character}: corrective on unknown {c.controllers}")

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.controllers]

    @property
    def lower(self) -> np.ndarray:
        return np.array([c.min for c in self.controllers])

    @property
    def upper(self) -> np.ndarray:
        return np.array([c.max for c in self.controllers])

    def vector(self, values: Mapping[str, float]) -> np.ndarray:
        """A controller vector (rig order) from a name → value mapping; others default."""
        unknown = set(values) - set(self.names)
        if unknown:
            raise RigError(f"{self.character}: unknown controller(s) {sorted(unknown)}")
        return np.array([values.get(c.name, c.default) for c in self.controllers], float)

    def evaluate(
        self, x: np.ndarray | Mapping[str, float]
    ) -> tuple[dict[str, float], dict[str, float]]:
        """(morph target weights, joint angles) for a controller vector or mapping."""
        if isinstance(x, Mapping):
            x = self.vector(x)
        x = np.clip(np.asarray(x, dtype=float), self.lower, self.upper)
        value = dict(zip(self.names, x, strict=True))
        out: dict[str, float] = {}
        for d in self.drivers:
            xs, ys = zip(*d.curve, strict=True)
            out[d.shape] = out.get(d.shape, 0.0) + float(np.interp(value[d.controller], xs, ys))
        for c in self.correctives:
            a, b = (max(value[n], 0.0) for n in c.controllers)
            out[c.shape] = out.get(c.shape, 0.0) + c.gain * a * b
        targets = {k: min(max(v, 0.0), 1.0) for k, v in out.items() if k not in self.joints}
        joints = {k: v for k, v in out.items() if k in self.joints}
        return targets, joints

    # -- storage ----------------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "schema": "emostudy.rig/1",
            "character": self.character,
            "controllers": [asdict(c) for c in self.controllers],
            "drivers": [
                {"controller": d.controller, "shape": d.shape, "curve": [list(p) for p in d.curve]}
                for d in self.drivers
            ],
            "correctives": [
                {"controllers": list(c.controllers), "shape": c.shape, "gain": c.gain}
                for c in self.correctives
            ],
            "joints": list(self.joints),
        }

    @classmethod
    def from_dict(cls, data: dict, source: str = "rig") -> Rig:
        if data.get("schema") != "emostudy.rig/1":
            raise RigError(f"{source}: schema must be 'emostudy.rig/1'")
        try:
            return cls(
                data["character"],
                [Controller(**c) for c in data["controllers"]],
                [
                    Driver(
                        d["controller"],
                        d["shape"],
                        tuple((float(x), float(y)) for x, y in d["curve"]),
                    )
                    for d in data["drivers"]
                ],
                [
                    Corrective(tuple(c["controllers"]), c["shape"], float(c["gain"]))
                    for c in data.get("correctives", [])
                ],
                tuple(data.get("joints", ())),
            )
        except (KeyError, TypeError) as exc:
            raise RigError(f"{source}: malformed rig: {exc}") from None

    def save(self, path: str | Path) -> Path:
        return atomic_write_text(path, json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> Rig:
        path = Path(path)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise RigError(f"{path}: cannot read rig: {exc}") from None
        return cls.from_dict(data, str(path))
