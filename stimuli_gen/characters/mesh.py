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
    origin: np.ndarray  # (3,) pivot
    axis: np.ndarray  # (3,) unit rotation axis
    weights: np.ndarray  # (V,) in [0, 1]


@dataclass
class Mesh:
    positions: np.ndarray  # (V, 3) float32
    colors: np.ndarray  # (V, 3) float32 in [0, 1]
    faces: np.ndarray  # (F, 3) uint32
    targets: dict[str, np.ndarray] = field(default_factory=dict)  # name → (V, 3) offsets
    joints: dict[str, Joint] = field(default_factory=dict)
    groups: dict[str, np.ndarray] = field(default_factory=dict)  # name → vertex indices
    # The 68 landmark vertices of an imported face (ours are found from the groups).
    landmarks: np.ndarray | None = None

    # name -> (array, its nonzero rows, those rows of it): posing touches only the vertices
    # a shape moves (a tenth of the mesh for most), the same sums as a dense pass.
    _supports: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def _support(self, name: str, values: np.ndarray) -> tuple[np.ndarray | slice, np.ndarray]:
        """(the rows ``values`` moves, ``values`` on those rows), kept per shape."""
        cached = self._supports.get(name)
        if cached is None or cached[0] is not values:
            nonzero = values != 0 if values.ndim == 1 else np.any(values != 0, axis=1)
            index = np.flatnonzero(nonzero)
            # A run of rows (a head turn moves every vertex) as a slice: the same elements
            # in the same order, without the gather and scatter of an index array.
            rows: np.ndarray | slice = index
            if len(index) and index[-1] - index[0] + 1 == len(index):
                rows = slice(int(index[0]), int(index[-1]) + 1)
            cached = self._supports[name] = (values, rows, values[rows])
        return cached[1], cached[2]

    def _flat_support(self, name: str, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(indices into the flattened V × 3 positions, the offsets there), kept per shape."""
        key = ("flat", name)
        cached = self._supports.get(key)
        if cached is None or cached[0] is not values:
            rows, offsets = self._support(name, values)
            if isinstance(rows, slice):
                rows = np.arange(rows.start, rows.stop)
            flat = (3 * rows[:, None] + np.arange(3)).reshape(-1)
            cached = self._supports[key] = (values, flat, np.ascontiguousarray(offsets).reshape(-1))
        return cached[1], cached[2]

    def _joint_support(
        self, name: str, weights: np.ndarray
    ) -> tuple[np.ndarray | slice, np.ndarray]:
        """(the rows a joint moves, their weights as a float64 column), kept per joint: the
        products a float32 weight gives, without casting it in every frame."""
        key = ("joint", name)
        cached = self._supports.get(key)
        if cached is None or cached[0] is not weights:
            rows, w = self._support(name, weights)
            cached = self._supports[key] = (weights, rows, w.astype(np.float64)[:, None])
        return cached[1], cached[2]

    @property
    def n_vertices(self) -> int:
        return len(self.positions)

    def pose(
        self,
        target_weights: Mapping[str, float] | None = None,
        joint_angles: Mapping[str, float] | None = None,
    ) -> np.ndarray:
        """Posed vertex positions: morph targets first, then joints (radians), each in the
        mesh's own order (so a head turn comes after the jaw it carries)."""
        tw, ja = dict(target_weights or {}), dict(joint_angles or {})
        unknown = (set(tw) - set(self.targets)) | (set(ja) - set(self.joints))
        if unknown:
            raise KeyError(f"unknown shape(s) {sorted(unknown)}")
        p = self.positions.astype(np.float64)
        # The weighted targets' offsets added by one unbuffered add, element by element in
        # target order: each coordinate gets the sums one target at a time would give, in
        # the same order (the same bits, in a quarter of the time). A product is float32 or
        # float64 as the weight's type makes it, as before.
        index, values = [], []
        for name, t in self.targets.items():
            if tw.get(name):
                flat_index, flat_offsets = self._flat_support(name, t)
                index.append(flat_index)
                values.append(tw[name] * flat_offsets)
        if index:
            np.add.at(
                p.reshape(-1), np.concatenate(index), np.concatenate(values, dtype=np.float64)
            )  # one dtype: the fast loop
        for name, j in self.joints.items():
            angle = ja.get(name)
            if not angle:
                continue
            rows, weights = self._joint_support(name, j.weights)
            q = p[rows]  # a view for a run of rows (a head turn)
            # q + w · (((q − origin) R^T + origin) − q), with two temporaries instead of six.
            moved = (q - j.origin) @ rotation(j.axis, angle).T
            moved += j.origin
            moved -= q
            moved *= weights
            if isinstance(rows, slice):
                q += moved
            else:
                p[rows] = q + moved
        return p.astype(F32)


def rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """3×3 rotation matrix about a unit ``axis`` (Rodrigues)."""
    x, y, z = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    c, s = np.cos(angle), np.sin(angle)
    C = 1 - c
    return np.array(
        [
            [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
            [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
            [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
        ]
    )


def vertex_normals(
    positions: np.ndarray, faces: np.ndarray, only: np.ndarray | None = None
) -> np.ndarray:
    """Area-weighted vertex normals; with ``only`` (sorted vertex indices, kept as one
    array) just those vertices get theirs, the same bits, from just the faces they touch
    (the rest are zero)."""
    f0, f1, f2, incidence = _face_tables(faces) if only is None else _subset_tables(faces, only)
    p = positions.astype(np.float64)
    fn = np.empty((len(f0), 3))
    a, b, c = p.take(f0, axis=0), p.take(f1, axis=0), p.take(f2, axis=0)
    u, v = b - a, c - a
    # The cross product written out: the same numbers as np.cross, in a third of the time.
    fn[:, 0] = u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1]
    fn[:, 1] = u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2]
    fn[:, 2] = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    # Summed per vertex in face order, as a scatter-add would, by a sparse product.
    n = incidence @ fn
    norm = np.sqrt(np.einsum("ij,ij->i", n, n))[:, None]
    return (n / np.where(norm == 0, 1, norm)).astype(F32)


_FACE_TABLES: dict[int | tuple[int, int], tuple] = {}


def _face_tables(faces: np.ndarray) -> tuple:
    """Corner index arrays and the vertex × face incidence matrix, kept per faces array."""
    cached = _FACE_TABLES.get(id(faces))
    if cached is None or cached[0] is not faces:
        from scipy.sparse import csr_matrix

        f = np.asarray(faces, dtype=np.int64)
        n_faces = len(f)
        rows = f.reshape(-1)
        cols = np.repeat(np.arange(n_faces), 3)
        n_vertices = int(rows.max()) + 1 if n_faces else 0
        incidence = csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_vertices, n_faces))
        incidence.sort_indices()
        if len(_FACE_TABLES) > 16:
            _FACE_TABLES.clear()
        cached = _FACE_TABLES[id(faces)] = (
            faces,
            np.ascontiguousarray(f[:, 0]),
            np.ascontiguousarray(f[:, 1]),
            np.ascontiguousarray(f[:, 2]),
            incidence,
        )
    return cached[1:]


def _subset_tables(faces: np.ndarray, only: np.ndarray) -> tuple:
    key = (id(faces), id(only))
    cached = _FACE_TABLES.get(key)
    if cached is None or cached[0] is not faces or cached[1] is not only:
        from scipy.sparse import diags

        f0, f1, f2, incidence = _face_tables(faces)
        wanted = np.zeros(incidence.shape[0], dtype=bool)
        wanted[only] = True
        touching = np.flatnonzero(wanted[f0] | wanted[f1] | wanted[f2])
        # Columns kept in their order, so each row sums the same faces in the same order.
        sub = (diags(wanted.astype(float)) @ incidence[:, touching]).tocsr()
        sub.eliminate_zeros()
        sub.sort_indices()
        cached = _FACE_TABLES[key] = (faces, only, f0[touching], f1[touching], f2[touching], sub)
    return cached[2:]


def ellipsoid(
    center: Iterable[float],
    radii: Iterable[float],
    nu: int = 48,
    nv: int = 32,
    color: Iterable[float] | Callable[[np.ndarray], np.ndarray] = (0.8, 0.8, 0.8),
    shape: Callable[[np.ndarray], np.ndarray] | None = None,
    v_range: tuple[float, float] = (0.0, np.pi),
    keep: Callable[[np.ndarray], np.ndarray] | None = None,
) -> Mesh:
    """A UV ellipsoid; ``shape`` maps unit-sphere directions (N, 3) to radius factors,
    ``color`` is a colour or a function of the unit directions; ``v_range`` cuts a cap
    (polar angle from +y); ``keep`` (directions → bool) drops the other vertices and their
    faces (the back of a part that the fixed camera never sees)."""
    center, radii = np.asarray(center, dtype=np.float64), np.asarray(radii, dtype=np.float64)
    v = np.linspace(*v_range, nv + 1)
    u = np.linspace(0, 2 * np.pi, nu, endpoint=False)
    vv, uu = np.meshgrid(v, u, indexing="ij")
    d = np.stack([np.sin(vv) * np.sin(uu), np.cos(vv), np.sin(vv) * np.cos(uu)], -1)
    d = d.reshape(-1, 3)
    r = shape(d)[:, None] if shape is not None else 1.0
    pos = center + d * radii * r
    cols = (
        color(d) if callable(color) else np.tile(np.asarray(color, dtype=np.float64), (len(d), 1))
    )
    quads: list[tuple[int, int, int]] = []
    for i in range(nv):
        for j in range(nu):
            a, b = i * nu + j, i * nu + (j + 1) % nu
            c, e = a + nu, b + nu
            quads += [(a, c, b), (b, c, e)]
    faces = np.array(quads, dtype=np.int64)
    if keep is not None:
        kept = np.asarray(keep(d), dtype=bool)
        faces = faces[kept[faces].all(axis=1)]
        new_index = np.cumsum(kept) - 1
        faces, pos, cols = new_index[faces], pos[kept], np.asarray(cols)[kept]
    return Mesh(pos.astype(F32), np.asarray(cols, dtype=F32), faces.astype(np.uint32))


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
    return Mesh(np.concatenate(pos), np.concatenate(col), np.concatenate(faces), groups=groups)
