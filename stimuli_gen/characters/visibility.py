"""Which triangles the fixed study camera can ever see, so that clips draw only those.

About half of a head's triangles never reach a pixel from the front: the skin under the hair,
the far side of lids and lips, the inside of the mouth behind the teeth. On llvmpipe every
triangle costs time whether or not it wins the depth test, so :func:`find_visible` renders
triangle ids (the surface pass and the ink pass apart) over many poses, at twice the study
resolution, and keeps every triangle that ever shows plus a margin of ``rings`` neighbours.
``characters build`` stores the result as ``visible.json`` beside the rig; the renderer draws
the subsets only for the camera they were computed for.

>>> from stimuli_gen.characters.assets_io import character
>>> kip = character("kip")
>>> vis = find_visible(kip, size=256, n_random=20, n_corners=10)   # a quick, coarse pass
>>> len(vis.surface) < 0.6 * len(kip.mesh.faces)
True
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from emostudy.atomic import atomic_write_text

__all__ = ["Visibility", "find_visible", "load_visibility", "save_visibility", "id_pass"]

SCHEMA = "emostudy.visible/1"

_ID_FRAGMENT = """
#version 330
uniform int base;
out vec4 color;
void main() {
    int id = gl_PrimitiveID + base + 1;   // 0 is the background
    color = vec4(float(id & 255), float((id >> 8) & 255), float((id >> 16) & 255), 255.0)
            / 255.0;
}
"""


@dataclass(frozen=True)
class Visibility:
    """The triangles (indices into the mesh's faces) each pass draws, for one camera."""

    camera: dict  # eye, target, fov of the camera the sets are valid for
    surface: np.ndarray  # face indices drawn shaded
    ink: np.ndarray  # face indices drawn as the outline hull
    n_faces: int

    def matches(self, camera, n_faces: int) -> bool:
        return n_faces == self.n_faces and _camera_dict(camera) == self.camera

    def vertices(self, faces: np.ndarray) -> np.ndarray:
        """The vertices either pass draws (sorted; the same array on every call)."""
        if "_vertices" not in self.__dict__:
            used = np.unique(np.concatenate([faces[self.surface].ravel(), faces[self.ink].ravel()]))
            object.__setattr__(self, "_vertices", used)
        return self.__dict__["_vertices"]


def _camera_dict(camera) -> dict:
    return {
        "eye": [round(float(x), 6) for x in camera.eye],
        "target": [round(float(x), 6) for x in camera.target],
        "fov": round(float(camera.fov), 6),
    }


def _ranges(indices: np.ndarray) -> list[list[int]]:
    """Sorted indices as [start, stop) runs (a short, readable file)."""
    if len(indices) == 0:
        return []
    breaks = np.flatnonzero(np.diff(indices) != 1)
    starts = np.concatenate([[indices[0]], indices[breaks + 1]])
    stops = np.concatenate([indices[breaks] + 1, [indices[-1] + 1]])
    return [[int(a), int(b)] for a, b in zip(starts, stops, strict=True)]


def _from_ranges(runs: list[list[int]]) -> np.ndarray:
    if not runs:
        return np.zeros(0, dtype=np.int64)
    return np.concatenate([np.arange(a, b) for a, b in runs]).astype(np.int64)


def _dilate(mask: np.ndarray, faces: np.ndarray, n_vertices: int, rings: int) -> np.ndarray:
    """Add every triangle that shares a vertex with one in ``mask``, ``rings`` times."""
    from scipy.sparse import csr_matrix

    inc = csr_matrix(
        (
            np.ones(faces.size),
            (np.repeat(np.arange(len(faces)), 3), faces.reshape(-1).astype(np.int64)),
        ),
        shape=(len(faces), n_vertices),
    )
    for _ in range(rings):
        mask = (inc @ ((inc.T @ mask.astype(float)) > 0).astype(float)) > 0
    return mask


def probe_poses(rig, n_random: int = 200, n_corners: int = 50, seed: int = 0) -> np.ndarray:
    """Controller vectors that span the rig: uniform draws and random corners of its box
    (every controller at one end), the extremes a solution can reach after clamping."""
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(rig.lower, dtype=float), np.asarray(rig.upper, dtype=float)
    uniform = lo + rng.random((n_random, len(lo))) * (hi - lo)
    corners = np.where(rng.random((n_corners, len(lo))) < 0.5, lo, hi)
    return np.concatenate([np.zeros((1, len(lo))).clip(lo, hi), uniform, corners])


@contextlib.contextmanager
def id_pass(r, faces: np.ndarray, n_vertices: int) -> Iterator[Callable[[np.ndarray], np.ndarray]]:
    """``draw(positions)`` → the H × W triangle ids ``r``'s camera sees (0: background;
    ``n + 1 …`` for the outline ink of triangle ``id - n - 1``), in ``r``'s GL context."""
    from stimuli_gen.characters.mesh import vertex_normals

    n = len(faces)
    ctx = r.ctx
    with ctx:  # this renderer's GL context, whichever was made last
        prog = ctx.program(vertex_shader=r.vertex_shader, fragment_shader=_ID_FRAGMENT)
        prog["mvp"].write(r.mvp.T.astype("f4").tobytes())
        ibo = ctx.buffer(np.ascontiguousarray(faces, dtype="u4").tobytes())
        vbo = ctx.buffer(reserve=n_vertices * 6 * 4, dynamic=True)
        vao = ctx.vertex_array(prog, [(vbo, "3f 3f", "in_pos", "in_normal")], index_buffer=ibo)

        def draw(pos: np.ndarray) -> np.ndarray:
            vbo.write(np.concatenate([pos, vertex_normals(pos, faces)], 1).astype("f4").tobytes())
            r.msaa.use()
            ctx.clear(0.0, 0.0, 0.0, 0.0)
            ctx.enable(ctx.DEPTH_TEST | ctx.CULL_FACE)
            for base, front, inflate in ((0, "ccw", 0.0), (n, "cw", r.outline)):
                ctx.front_face = front
                prog["base"].value, prog["inflate"].value = base, inflate
                vao.render()
            px = np.frombuffer(r.msaa.read(components=4), np.uint8).reshape(r.size, r.size, 4)
            return (
                px[..., 0].astype(np.int64)
                | (px[..., 1].astype(np.int64) << 8)
                | (px[..., 2].astype(np.int64) << 16)
            )[::-1]

        try:
            yield draw
        finally:
            for obj in (vao, vbo, ibo, prog):
                obj.release()


def find_visible(
    character,
    size: int = 1024,
    rings: int = 1,
    n_random: int = 400,
    n_corners: int = 100,
    seed: int = 0,
    renderer=None,
) -> Visibility:
    """Render triangle ids over the key poses, the ARKit setup poses and
    :func:`probe_poses`; keep what shows, plus ``rings`` of neighbours."""
    from stimuli_gen.render.renderer import Renderer

    r = renderer or Renderer(size, samples=0)
    mesh = character.mesh
    n = len(mesh.faces)
    seen = np.zeros(2 * n, dtype=bool)
    poses = [
        *character.key_poses.values(),
        *character.arkit_poses.values(),
        *probe_poses(character.rig, n_random, n_corners, seed),
    ]
    with id_pass(r, mesh.faces, mesh.n_vertices) as draw:
        for controls in poses:
            ids = draw(character.pose(controls)).reshape(-1)
            seen[ids[ids > 0] - 1] = True
    surface = _dilate(seen[:n], mesh.faces, mesh.n_vertices, rings)
    ink = _dilate(seen[n:], mesh.faces, mesh.n_vertices, rings)
    return Visibility(_camera_dict(r.camera), np.flatnonzero(surface), np.flatnonzero(ink), n)


def save_visibility(vis: Visibility, path: Path) -> Path:
    return atomic_write_text(
        path,
        json.dumps(
            {
                "schema": SCHEMA,
                "camera": vis.camera,
                "n_faces": vis.n_faces,
                "surface": _ranges(vis.surface),
                "ink": _ranges(vis.ink),
            },
            indent=None,
        )
        + "\n",
    )


def load_visibility(path: Path) -> Visibility | None:
    """The stored sets, or None when the file is absent (then every triangle is drawn)."""
    if not path.exists():
        return None
    d = json.loads(path.read_text(encoding="utf-8"))
    if d.get("schema") != SCHEMA:
        raise ValueError(f"{path}: schema {d.get('schema')!r}, expected {SCHEMA!r}")
    return Visibility(
        d["camera"], _from_ranges(d["surface"]), _from_ranges(d["ink"]), int(d["n_faces"])
    )
