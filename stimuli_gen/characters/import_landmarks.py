"""The 68 landmark vertices of an imported character (``landmarks.json``)."""

from __future__ import annotations

import numpy as np

__all__ = ["landmark_vertices_of"]


def landmark_vertices_of(ch) -> tuple[np.ndarray, str]:
    """68 vertices: the tracker's landmarks on a neutral render, else our characters' layout
    (nova's landmarks where they fall in the same frame). Each is a vertex the camera sees
    within a few pixels of its point; for the inner face (brows, eyes, nose, lips) the one
    that moves most with the ARKit setup poses, since a landmark must follow its part (a lip
    corner on the lip, not on the cheek beside it)."""
    from stimuli_gen.characters.assets_io import character
    from stimuli_gen.characters.landmarks import landmark_vertices
    from stimuli_gen.characters.visibility import id_pass
    from stimuli_gen.frontend.registration import definition_offset
    from stimuli_gen.frontend.tracker import FaceTracker, to68
    from stimuli_gen.render.renderer import Camera, Renderer

    mesh = ch.mesh
    pos = mesh.positions
    image = Renderer(512, samples=4).render(pos, mesh.colors, mesh.faces)
    face = FaceTracker().find(image)
    points, source = None, ""
    if face is not None:
        # The render is the study frame; the offset is where our landmark vertices sit
        # against the tracker's points (the contours are defined differently).
        p68 = to68(face.points) + definition_offset()
        if not np.isnan(p68).any():
            points, source = p68, "the face tracker on a neutral render"
    if points is None:
        nova = character("nova")
        points = Camera(512).project(nova.mesh.positions[landmark_vertices(nova.mesh)])
        source = "our characters' layout (the face tracker found no face on its render)"
    with id_pass(Renderer(512, samples=0), mesh.faces, mesh.n_vertices) as draw:
        ids = draw(pos)
    cam = Camera(512)
    proj = cam.project(pos)
    motion = np.zeros(len(pos))
    for pose in ch.arkit_poses.values():
        motion = np.maximum(motion, np.linalg.norm(cam.project(ch.pose(pose)) - proj, axis=1))
    seen = np.zeros(len(pos), dtype=bool)
    shown = np.unique(ids[(ids > 0) & (ids <= len(mesh.faces))]) - 1
    seen[mesh.faces[shown].reshape(-1)] = True
    out = []
    for k, (x, y) in enumerate(points):
        d = np.linalg.norm(proj - (x, y), axis=1)
        near = np.flatnonzero(seen & (d <= 6.0))
        if not len(near):
            near = np.flatnonzero(seen) if seen.any() else np.arange(len(pos))
            out.append(int(near[np.argmin(d[near])]))
            continue
        score = d[near] - (0.5 * np.minimum(motion[near], 8.0) if k >= 17 else 0.0)
        out.append(int(near[np.argmin(score)]))
    return np.array(out, dtype=np.int64), source
