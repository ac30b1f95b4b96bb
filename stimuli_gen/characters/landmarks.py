"""The 68-point facial landmark convention on our meshes, and the paper's 49-point subset.

68 points (iBUG 300-W / Multi-PIE order): 0–16 jaw line (subject's right ear → chin → left
ear), 17–21 right brow, 22–26 left brow (outer → inner, inner → outer), 27–30 nose bridge,
31–35 nose base, 36–41 right eye, 42–47 left eye (corner, two upper, corner, two lower),
48–59 outer lips, 60–67 inner lips. "Right" is the subject's right, the image's left (−x).
The paper's 49 points (as IntraFace and the paper's section 3.2 use them) drop the jaw line
(0–16) and the two inner lip corners (60, 64).

Each point is one vertex of the mesh, picked once from the rest pose by its part and
position, so that it follows the part when the face moves (a lid when the eye closes).
"""

from __future__ import annotations

import numpy as np

from stimuli_gen.characters.mesh import Mesh

__all__ = ["landmark_vertices", "SUBSET_49"]

SUBSET_49 = tuple(i for i in range(17, 68) if i not in (60, 64))


def _pick(pos: np.ndarray, idx: np.ndarray, score: np.ndarray) -> int:
    return int(idx[int(np.argmax(score))])


def _along(pos, idx, xs, edge: str) -> list[int]:
    """For each x, the vertex of ``idx`` nearest that x on the top or bottom edge (front)."""
    out = []
    p = pos[idx]
    front = p[:, 2] >= np.percentile(p[:, 2], 40)
    for x in xs:
        near = front & (np.abs(p[:, 0] - x) <= 0.03)
        cand = np.flatnonzero(near) if near.any() else np.flatnonzero(front)
        key = p[cand, 1] if edge == "top" else -p[cand, 1]
        out.append(int(idx[cand[int(np.argmax(key))]]))
    return out


def landmark_vertices(mesh: Mesh) -> np.ndarray:
    """68 vertex indices of a face built by ``face.build_face`` (or those an imported
    character carries, found when it was imported: :mod:`stimuli_gen.characters.importer`)."""
    if mesh.landmarks is not None:
        return mesh.landmarks
    pos = mesh.positions.astype(np.float64)
    g = mesh.groups
    skin = g["skin"]
    sp = pos[skin]
    pts: list[int] = []
    # Jaw line: the extreme skin points of the front half, from −x round the chin to +x.
    front = sp[:, 2] > 0.1
    for theta in np.linspace(np.radians(185), np.radians(355), 17):
        d = np.array([np.cos(theta), np.sin(theta)])
        score = np.where(front, sp[:, :2] @ d, -np.inf)
        pts.append(int(skin[int(np.argmax(score))]))
    for side in ("R", "L"):
        b = g[f"brow_{side}"]
        xs = np.linspace(pos[b, 0].min(), pos[b, 0].max(), 7)[1:-1]
        pts += _along(pos, b, xs, "top")
    nose = g["nose"]
    tip = _pick(pos, nose, pos[nose, 2])
    eye_y = pos[g["eye_L"], 1].mean()
    for y in np.linspace(eye_y, pos[tip, 1], 4)[:3]:
        pts.append(_pick(pos, skin, -np.abs(sp[:, 0]) * 4 - np.abs(sp[:, 1] - y) + sp[:, 2]))
    pts.append(tip)
    nb = pos[nose]
    lowest = nb[:, 1] <= np.percentile(nb[:, 1], 25)
    for x in np.linspace(nb[:, 0].min() * 0.8, nb[:, 0].max() * 0.8, 5):
        score = np.where(lowest, -np.abs(nb[:, 0] - x) + 0.1 * nb[:, 2], -np.inf)
        pts.append(int(nose[int(np.argmax(score))]))
    for side in ("R", "L"):
        up, low = g[f"lidUpper_{side}"], g[f"lidLower_{side}"]
        rim = up[pos[up, 1] <= np.percentile(pos[up, 1], 15)]  # the lid's edge
        rim = rim[pos[rim, 2] > np.median(pos[rim, 2])]
        lrim = low[pos[low, 1] >= np.percentile(pos[low, 1], 85)]
        lrim = lrim[pos[lrim, 2] > np.median(pos[lrim, 2])]
        x0, x1 = pos[rim, 0].min(), pos[rim, 0].max()
        c0 = _pick(pos, rim, -pos[rim, 0])
        c1 = _pick(pos, rim, pos[rim, 0])
        t1, t2 = (
            _pick(pos, rim, -np.abs(pos[rim, 0] - x))
            for x in (x0 + (x1 - x0) / 3, x0 + 2 * (x1 - x0) / 3)
        )
        b2, b1 = (
            _pick(pos, lrim, -np.abs(pos[lrim, 0] - x))
            for x in (x0 + 2 * (x1 - x0) / 3, x0 + (x1 - x0) / 3)
        )
        pts += [c0, t1, t2, c1, b2, b1]
    lu, ll = g["lipUpper"], g["lipLower"]
    x0, x1 = pos[lu, 0].min(), pos[lu, 0].max()
    corner_r, corner_l = _pick(pos, lu, -pos[lu, 0]), _pick(pos, lu, pos[lu, 0])
    pts.append(corner_r)
    pts += _along(pos, lu, np.linspace(x0, x1, 7)[1:-1], "top")
    pts.append(corner_l)
    pts += _along(pos, ll, np.linspace(x1, x0, 7)[1:-1], "bottom")
    pts.append(_pick(pos, lu, -pos[lu, 0] * 0.9 - pos[lu, 1]))  # inner corners
    pts += _along(pos, lu, np.linspace(x0, x1, 5)[1:-1], "bottom")
    pts.append(_pick(pos, lu, pos[lu, 0] * 0.9 - pos[lu, 1]))
    pts += _along(pos, ll, np.linspace(x1, x0, 5)[1:-1], "top")
    assert len(pts) == 68, len(pts)
    return np.array(pts, dtype=np.int64)
