"""Where an imported character's head is, and what of it the study frame keeps: the map
from the file's world into the study camera's head frame, the body below the frame cut
away, and a mesh refused that would cost the renderer minutes a frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stimuli_gen.characters.import_poses import CharacterImportError
from stimuli_gen.characters.mesh import Joint, Mesh, rotation, vertex_normals
from stimuli_gen.characters.scene import Scene

__all__ = ["frame_head", "framed_faces", "compact", "check_cost", "HEAD_CENTRE", "HEAD_SIZE"]

# Where our characters' heads sit in the study camera (nova's skin box): imported heads are
# fitted into it.
HEAD_CENTRE = np.array([0.0, 0.07, 0.19])
HEAD_SIZE = np.array([2.14, 2.37])  # width, height
# The study camera sees |y| < 1.7 at the head; a head turn or nod stays well inside these.
CROP_BELOW, CROP_SIDE = -2.6, 3.0
MAX_TRIANGLES = 2_000_000
# How many times over the triangles may cover the study frame: our heads cover it about
# once; 2,000 stacked copies of one triangle (a 70 KB file) covered it 440 times, and
# working out what the camera sees ran for minutes (issue 47).
MAX_OVERDRAW = 32.0


def check_cost(ch, path: Path) -> None:
    """Refuse a mesh that would take the renderer minutes a frame: too many triangles, or
    triangles that cover the study frame many times over."""
    from stimuli_gen.render.renderer import shared_renderer

    faces = ch.mesh.faces.astype(np.int64)
    if len(faces) > MAX_TRIANGLES:
        raise CharacterImportError(
            f"{path}: {len(faces)} triangles in the frame, more than {MAX_TRIANGLES:,}"
        )
    size = 256
    px = np.clip(shared_renderer(size, samples=0).project(ch.mesh.positions), -size, 2 * size)
    t = px[faces]
    area = 0.5 * np.abs(
        (t[:, 1, 0] - t[:, 0, 0]) * (t[:, 2, 1] - t[:, 0, 1])
        - (t[:, 2, 0] - t[:, 0, 0]) * (t[:, 1, 1] - t[:, 0, 1])
    )
    cover = float(area.sum()) / size**2
    if cover > MAX_OVERDRAW:
        raise CharacterImportError(
            f"{path}: its triangles cover the study frame {cover:.0f} times over (at most "
            f"{MAX_OVERDRAW:.0f}): stacked copies of a mesh?"
        )


def frame_head(
    scene: Scene, head: int | None, facing: str | None, vrm: str
) -> tuple[np.ndarray, dict]:
    """The 4 × 4 map from the file's world space into the study camera's head frame."""
    moved = np.zeros(len(scene.positions), dtype=bool)
    for t in scene.targets.values():
        moved |= np.abs(t).sum(1) > 0
    if head is not None and (scene.bone_weights(head) > 0.5).sum() >= 4:
        inside, source = scene.bone_weights(head) > 0.5, "its head bone"
    else:
        inside = np.isin(scene.owner, np.unique(scene.owner[moved]))
        source = "the meshes with morph targets"
        span = np.ptp(scene.positions[inside], axis=0)
        if span[1] > 3 * np.ptp(scene.positions[moved], axis=0)[1]:
            # One mesh for the whole body: the morph targets' region is the face.
            inside, source = moved, "the region its morph targets move"
    if facing is None:
        if vrm == "0.x":
            facing = "-z"  # VRM 0.x avatars face -Z (1.0 and glTF: +Z)
        else:
            n = vertex_normals(scene.positions, scene.faces)[moved]
            facing = "-z" if n[:, 2].sum() < 0 else "+z"
    turn = np.eye(4)
    if facing == "-z":
        turn[:3, :3] = rotation(np.array([0.0, 1.0, 0.0]), np.pi)
    p = scene.positions[inside] @ turn[:3, :3].T
    lo, hi = p.min(0), p.max(0)
    size = hi - lo
    if size[0] <= 0 or size[1] <= 0:
        raise CharacterImportError(
            f"{scene.doc.path}: the head has no extent (all its vertices at one point?)"
        )
    scale = float(min(HEAD_SIZE[0] / size[0], HEAD_SIZE[1] / size[1]))
    m = np.eye(4)
    m[:3, :3] = scale * np.eye(3)
    m[:3, 3] = HEAD_CENTRE - scale * (lo + hi) / 2
    return m @ turn, {"scale": scale, "facing": facing, "head": source}


def framed_faces(mesh: Mesh, head_and_neck: np.ndarray | None = None) -> np.ndarray:
    """Which triangles to keep: not those far outside the frame (a full-body avatar's body),
    which would cost every frame and show nothing. With ``head_and_neck`` (the vertices
    that follow the neck bone), only the triangles that touch those: the study shows a head
    and neck, not the shoulders below them."""
    p = mesh.positions
    inside = (p[:, 1] > CROP_BELOW) & (np.abs(p[:, 0]) < CROP_SIDE)
    if head_and_neck is not None:
        inside &= head_and_neck
    return inside[mesh.faces].any(axis=1)


def compact(mesh: Mesh) -> Mesh:
    """The mesh without the vertices no triangle uses."""
    used = np.unique(mesh.faces)
    if len(used) == mesh.n_vertices:
        return mesh
    new = np.full(mesh.n_vertices, -1, dtype=np.int64)
    new[used] = np.arange(len(used))
    out = Mesh(
        mesh.positions[used],
        mesh.colors[used],
        new[mesh.faces].astype(np.uint32),
        {k: v[used] for k, v in mesh.targets.items()},
    )
    out.joints = {k: Joint(j.origin, j.axis, j.weights[used]) for k, j in mesh.joints.items()}
    return out
