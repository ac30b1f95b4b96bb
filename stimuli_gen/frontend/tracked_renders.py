"""Our rendered human identities through the tracker: what the tracker's points are on
faces whose true expression is known (``emostudy train`` fits the tracked-features map on
them; the front end's tests measure the tracker and the blendshape network with them)."""

from __future__ import annotations

import numpy as np

from emostudy.cache import per_process
from emostudy.progress import Progress
from stimuli_gen.frontend.tracker import MESH_POINTS, FaceTracker

__all__ = ["tracked_set"]


def _render_and_track(job: tuple) -> np.ndarray:
    """Worker: render identity ``aid`` with each row's weights and head pose at ``size``²
    and track it → the mesh points (NaN where no face was found)."""
    from stimuli_gen.humans.identities import identity
    from stimuli_gen.render.renderer import shared_renderer

    aid, weights, head, size = job
    face = identity(aid)
    r = shared_renderer(size, samples=4)
    tracker = per_process("face-tracker", FaceTracker)
    points = np.full((len(weights), MESH_POINTS, 3), np.nan)
    for k, (w, (yaw, pitch, roll)) in enumerate(zip(weights, head, strict=True)):
        targets, joints = face.shapes(w)
        joints.update(headYaw=float(yaw), headPitch=float(pitch), headRoll=float(roll))
        img = r.render(face.mesh.pose(targets, joints), face.mesh.colors, face.mesh.faces)
        found = tracker.find(img)
        if found is not None:
            points[k] = found.points
    return points


def tracked_set(
    identities,
    weights,
    head,
    size: int = 384,
    workers: int | None = None,
    progress: Progress | None = None,
    desc: str = "renders",
    chunk: int = 50,
) -> np.ndarray:
    """The tracked mesh points (N × 478 × 3, NaN where no face was found) of renders of
    ``identities`` (one per row) with those ARKit ``weights`` and ``head`` poses."""
    from emostudy.parallel import run_jobs

    ids = np.asarray(identities)
    jobs = []
    for aid in sorted(set(ids.tolist())):
        rows = np.flatnonzero(ids == aid)
        for s in range(0, len(rows), chunk):
            part = rows[s : s + chunk]
            jobs.append((part, (aid, weights[part], head[part], size)))
    out = run_jobs(_render_and_track, [j for _, j in jobs], workers, progress, desc)
    points = np.full((len(ids), MESH_POINTS, 3), np.nan)
    for (rows, _), p in zip(jobs, out, strict=True):
        points[rows] = p
    return points
