"""A foreign character's textures and transparent parts, baked into the vertex colours we draw.

Our renderer draws vertex colours (one toon shader for every character). A file's look is
in its textures: a face painted at a few texels a pixel, irises, highlights and brows
drawn as alpha-blended or cut-out decals over the skin. Sampled at the file's vertices
only, the face is a smear and the decals are lost. So each textured primitive is split
(every triangle into four, the same number of times over the primitive, so that no crack
opens between neighbours) while the texture shows detail between the vertices and the
triangles are larger than three pixels at the study camera; each vertex then takes the
texture's colour at its UV (bilinear, repeat). Of a ``MASK`` or ``BLEND`` material the
triangles the texture leaves transparent (alpha under the cut-off, 0.5 for a blend) are
dropped, so a decal keeps its shape to the pixel. Morph targets and bone weights of the
new vertices are the means of their edges' ends, exact for the straight edges a blend
shape moves.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from stimuli_gen.characters.mesh import Joint, Mesh

__all__ = ["Look", "bake", "sample"]

SCREEN_PX = 3.0  # split while the median edge is longer (pixels at the study camera)
DETAIL = 4 / 255  # … and the texture shows more than this between the vertices
MAX_LEVELS = 6  # a low-poly file's large triangles need them all
MAX_TRIANGLES = 400_000  # all primitives together, after the bake


@dataclass
class Look:
    """One primitive's material: its triangles (rows of the mesh's faces), the UVs and
    the untextured colour (base colour × vertex colour, RGBA) of the mesh's vertices, its
    base-colour texture (RGBA uint8) and how its alpha is used."""

    faces: np.ndarray  # row indices into the mesh's faces
    uv: np.ndarray | None  # V × 2 (the mesh's vertices; rows outside the look unused)
    tint: np.ndarray  # V × 4
    image: np.ndarray | None
    mode: str = "OPAQUE"  # OPAQUE, MASK or BLEND
    cutoff: float = 0.5
    emissive: tuple[float, float, float] = (0.0, 0.0, 0.0)  # added after the texture


def sample(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """RGBA (0–1) of ``image`` at ``uv`` (glTF's: v down the image), bilinear, repeat."""
    h, w = image.shape[:2]
    x = np.mod(uv[:, 0], 1.0) * w - 0.5
    y = np.mod(uv[:, 1], 1.0) * h - 0.5
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    img = image.astype(np.float64) / 255.0

    def at(xi, yi):
        return img[np.mod(yi, h), np.mod(xi, w)]

    top = at(x0, y0) * (1 - fx) + at(x0 + 1, y0) * fx
    bottom = at(x0, y0 + 1) * (1 - fx) + at(x0 + 1, y0 + 1) * fx
    return top * (1 - fy) + bottom * fy


def _detail(image: np.ndarray, uv: np.ndarray, faces: np.ndarray) -> float:
    """How much of the texture the vertices miss: the 99th percentile, over triangles, of
    the largest difference (RGBA, 0–1) between the texel at a triangle's centre and the
    mean of its corners' texels."""
    corners = sample(image, uv[faces.reshape(-1)]).reshape(len(faces), 3, 4).mean(1)
    centre = sample(image, uv[faces].mean(1))
    return float(np.percentile(np.abs(centre - corners).max(1), 99)) if len(faces) else 0.0


def _split(faces: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Each triangle into four at its edges' midpoints (shared by neighbours): the new
    faces, and for each new vertex the two vertices it is the midpoint of."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = np.sort(e, axis=1)
    pairs, inverse = np.unique(key, axis=0, return_inverse=True)
    mid = (n_vertices + inverse.reshape(3, -1)).T  # per face: mid of 01, 12, 20
    a, b, c = faces.T
    ab, bc, ca = mid.T
    out = np.concatenate([np.c_[a, ab, ca], np.c_[ab, b, bc], np.c_[ca, bc, c], np.c_[ab, bc, ca]])
    return out, pairs


def bake(
    mesh: Mesh,
    looks: list[Look],
    project: Callable[[np.ndarray], np.ndarray] | None,
    size: int = 512,
    extra: dict[str, np.ndarray] | None = None,
) -> tuple[Mesh, dict[str, np.ndarray]]:
    """``mesh`` with its looks baked (see the module docstring); ``project`` maps its
    positions to the study camera's pixels (``size`` square), only the triangles in that
    frame are split, and without it none. ``extra`` per-vertex arrays are carried to the
    new vertices (means) and returned."""
    pos = mesh.positions.astype(np.float64)
    px = project(pos) if project is not None else None
    arrays: dict[str, np.ndarray] = {
        "pos": pos,
        "color": np.zeros((len(pos), 4)),
        "uv": np.zeros((len(pos), 2)),
        **{f"t:{k}": v.astype(np.float64) for k, v in mesh.targets.items()},
        **{f"j:{k}": j.weights.astype(np.float64) for k, j in mesh.joints.items()},
        **{f"x:{k}": v.astype(np.float64) for k, v in (extra or {}).items()},
    }
    if px is not None:
        arrays["px"] = px
    kept: list[np.ndarray] = []
    budget = MAX_TRIANGLES - len(mesh.faces)
    for look in looks:
        faces = mesh.faces[look.faces].astype(np.int64)
        vs = np.unique(faces)
        arrays["color"][vs] = look.tint[vs]
        if look.image is None or look.uv is None:
            arrays["color"][vs, :3] += look.emissive
            kept.append(faces)
            continue
        arrays["uv"][vs] = look.uv[vs]
        if px is not None:
            p = arrays["px"][faces]
            framed = ((p >= -size * 0.1) & (p <= size * 1.1)).all(2).any(1)
        else:
            framed = np.zeros(len(faces), dtype=bool)
        fine = faces[framed]
        for _ in range(MAX_LEVELS if px is not None else 0):
            q = arrays["px"][fine]
            edge = np.linalg.norm(q - np.roll(q, 1, axis=1), axis=2).max(1)
            if (
                not len(fine)
                or np.median(edge) <= SCREEN_PX
                or len(fine) * 3 > budget
                or _detail(look.image, arrays["uv"], fine) <= DETAIL
            ):
                break
            fine, pairs = _split(fine, len(arrays["pos"]))
            for k, v in arrays.items():
                arrays[k] = np.concatenate([v, 0.5 * (v[pairs[:, 0]] + v[pairs[:, 1]])])
        budget -= len(fine) - int(framed.sum())
        faces = np.concatenate([faces[~framed], fine])
        vs = np.unique(faces)
        texel = sample(look.image, arrays["uv"][vs])
        arrays["color"][vs] = arrays["color"][vs] * texel
        arrays["color"][vs, :3] += look.emissive
        if look.mode in ("MASK", "BLEND"):
            cutoff = look.cutoff if look.mode == "MASK" else 0.5
            alpha = arrays["color"][:, 3]
            faces = faces[alpha[faces].mean(1) >= cutoff]
        kept.append(faces)
    faces = np.concatenate(kept) if kept else np.zeros((0, 3), np.int64)
    out = Mesh(
        arrays["pos"].astype(np.float32),
        np.clip(arrays["color"][:, :3], 0.0, 1.0).astype(np.float32),
        faces.astype(np.uint32),
        {k[2:]: v.astype(np.float32) for k, v in arrays.items() if k.startswith("t:")},
    )
    out.joints = {
        k: Joint(j.origin, j.axis, arrays[f"j:{k}"].astype(np.float32))
        for k, j in mesh.joints.items()
    }
    return out, {k[2:]: v for k, v in arrays.items() if k.startswith("x:")}
