"""Triangle meshes with morph targets and rotation joints, posed on the CPU with numpy.

A character is one :class:`Mesh`: per-vertex colours (flat toon materials), named morph
targets (vertex offsets) and named joints (a rotation about an axis through a point, with a
weight per vertex). Posing is ``base + Σ wᵢ·targetᵢ``, then each joint's rotation blended by
its weights: the same arithmetic in the same order every time, so renders are reproducible.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Joint", "Mesh", "ellipsoid", "merge", "vertex_normals", "rotation"]

F32 = np.float32


@dataclass
class Joint:
    origin: np.ndarray            # (3,) pivot
    axis: np.ndarray              # (3,) unit rotation axis
    weights: np.ndarray           # (V,) in [0, 1]


@dataclass
class Mesh:
    positions: np.ndarray                      # (V, 3) float32
    colors: np.ndarray                         # (V, 3) float32 in [0, 1]
    faces: np.ndarray                          # (F, 3) uint32
    targets: dict[str, np.ndarray] = field(default_factory=dict)   # name → (V, 3) offsets
    joints: dict[str, Joint] = field(default_factory=dict)
    groups: dict[str, np.ndarray] = field(default_factory=dict)    # name → vertex indices

    @property
    def n_vertices(self) -> int:
        return len(self.positions)

    def pose(self, target_weights: Mapping[str, float] | None = None,
             joint_angles: Mapping[str, float] | None = None) -> np.ndarray:
        """Posed vertex positions: morph targets first, then joints (radians), each in the
        mesh's own order (so a head turn comes after the jaw it carries)."""
        tw, ja = dict(target_weights or {}), dict(joint_angles or {})
        unknown = (set(tw) - set(self.targets)) | (set(ja) - set(self.joints))
        if unknown:
            raise KeyError(f"unknown shape(s) {sorted(unknown)}")
        p = self.positions.astype(np.float64)
        for name, t in self.targets.items():
            if tw.get(name):
                p = p + tw[name] * t
        for name, j in self.joints.items():
            angle = ja.get(name)
            if not angle:
                continue
            moved = (p - j.origin) @ rotation(j.axis, angle).T + j.origin
            p = p + j.weights[:, None] * (moved - p)
        return p.astype(F32)


def rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """3×3 rotation matrix about a unit ``axis`` (Rodrigues)."""
    x, y, z = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    c, s = np.cos(angle), np.sin(angle)
    C = 1 - c
    return np.array([[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
                     [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
                     [z * x * C - y * s, z * y * C + x * s, c + z * z * C]])


def vertex_normals(positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals."""
    p = positions.astype(np.float64)
    a, b, c = p[faces[:, 0]], p[faces[:, 1]], p[faces[:, 2]]
    fn = np.cross(b - a, c - a)
    n = np.zeros_like(p)
    idx = faces.reshape(-1)
    for d in range(3):   # bincount: a scatter-add many times faster than np.add.at
        n[:, d] = np.bincount(idx, weights=np.repeat(fn[:, d], 3), minlength=len(p))
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return (n / np.where(norm == 0, 1, norm)).astype(F32)


def ellipsoid(center: Iterable[float], radii: Iterable[float], nu: int = 48, nv: int = 32,
              color: Iterable[float] | Callable[[np.ndarray], np.ndarray] = (0.8, 0.8, 0.8),
              shape: Callable[[np.ndarray], np.ndarray] | None = None,
              v_range: tuple[float, float] = (0.0, np.pi)) -> Mesh:
    """A UV ellipsoid; ``shape`` maps unit-sphere directions (N, 3) to radius factors,
    ``color`` is a colour or a function of the unit directions; ``v_range`` cuts a cap
    (polar angle from +y)."""
    center, radii = np.asarray(center, dtype=np.float64), np.asarray(radii, dtype=np.float64)
    v = np.linspace(*v_range, nv + 1)
    u = np.linspace(0, 2 * np.pi, nu, endpoint=False)
    vv, uu = np.meshgrid(v, u, indexing="ij")
    d = np.stack([np.sin(vv) * np.sin(uu), np.cos(vv), np.sin(vv) * np.cos(uu)], -1)
    d = d.reshape(-1, 3)
    r = shape(d)[:, None] if shape is not None else 1.0
    pos = center + d * radii * r
    cols = color(d) if callable(color) else np.tile(np.asarray(color, dtype=np.float64),
                                                    (len(d), 1))
    faces = []
    for i in range(nv):
        for j in range(nu):
            a, b = i * nu + j, i * nu + (j + 1) % nu
            c, e = a + nu, b + nu
            faces += [(a, c, b), (b, c, e)]
    return Mesh(pos.astype(F32), np.asarray(cols, dtype=F32), np.array(faces, dtype=np.uint32))


def merge(parts: Mapping[str, Mesh]) -> Mesh:
    """One mesh from named parts; each part's vertices become a group of that name."""
    pos, col, faces, groups = [], [], [], {}
    start = 0
    for name, m in parts.items():
        pos.append(m.positions)
        col.append(m.colors)
        faces.append(m.faces + start)
        groups[name] = np.arange(start, start + m.n_vertices)
        start += m.n_vertices
    return Mesh(np.concatenate(pos), np.concatenate(col), np.concatenate(faces),
                groups=groups)
