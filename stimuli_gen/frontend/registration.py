"""Registration: a real face's frame and points mapped onto the mean frontal face of the
512² study frame, where the classifier and the features were trained.

The tracker's 68 points (MediaPipe's mesh vertices) are not placed where our renders'
landmark vertices are: its nose base sits on the nostril wings, its eyelid points lower on
the lids. :func:`study_points` adds the mean difference, measured on the four actors'
neutral renders, so that a tracked face's features are measured as the trained ones."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from stimuli_gen.frontend.tracker import FaceTracker, to68

__all__ = [
    "STUDY_SIZE",
    "mean_frontal_face",
    "definition_offset",
    "registration",
    "register",
    "study_points",
]

STUDY_SIZE = 512  # the frame the pipeline's landmarks are in


@lru_cache(maxsize=1)
def _actor_points() -> tuple[np.ndarray, np.ndarray]:
    """(tracked, rendered): the 68 points of the four actors' neutral renders in the 512²
    study frame, by the tracker and by the meshes' landmark vertices; 4 × 68 × 2 each."""
    from stimuli_gen.characters.assets_io import actor
    from stimuli_gen.characters.catalog import ACTOR_IDS
    from stimuli_gen.characters.landmarks import landmark_vertices
    from stimuli_gen.render.renderer import Camera, Renderer

    r, camera = Renderer(STUDY_SIZE), Camera(STUDY_SIZE)
    tracker = FaceTracker()
    tracked, rendered = [], []
    for aid in ACTOR_IDS:
        a = actor(aid)
        face = tracker.find(r.render(a.mesh.positions, a.mesh.colors, a.mesh.faces))
        if face is None:
            raise RuntimeError(f"the tracker finds no face on actor {aid}'s neutral render")
        tracked.append(to68(face.points))
        rendered.append(camera.project(a.mesh.positions[landmark_vertices(a.mesh)]))
    return np.stack(tracked), np.stack(rendered)


def mean_frontal_face() -> np.ndarray:
    """The 68 points of the mean frontal face, in the 512² study frame: the tracker's points
    on the four actors' neutral faces as the study camera renders them (the framing the
    classifier was trained on, in the tracker's own definition of each point)."""
    return _actor_points()[0].mean(0)


def definition_offset() -> np.ndarray:
    """68 × 2: where our landmark vertices lie relative to the tracker's points, on the
    actors' neutral renders (the mean; pixels of the study frame)."""
    tracked, rendered = _actor_points()
    return (rendered - tracked).mean(0)


def registration(points68: np.ndarray) -> np.ndarray:
    """The 2 × 3 similarity (scale, rotation, shift) that best maps the 49 inner points onto
    the mean frontal face (least squares, Umeyama), as image → study frame."""
    from stimuli_gen.characters.landmarks import SUBSET_49

    src = np.asarray(points68, dtype=np.float64)[list(SUBSET_49)]
    dst = mean_frontal_face()[list(SUBSET_49)]
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    cov = b.T @ a / len(a)
    u, sig, vt = np.linalg.svd(cov)
    d = np.sign(np.linalg.det(u @ vt))
    rot = u @ np.diag([1.0, d]) @ vt
    scale = (sig * [1.0, d]).sum() / a.var(0).sum()
    m = scale * rot
    return np.c_[m, md - m @ ms]


def study_points(points68: np.ndarray) -> np.ndarray:
    """A tracked face's 68 points (image pixels) as the trained faces' landmarks: registered
    into the study frame, then moved by :func:`definition_offset`."""
    m = registration(points68)
    return np.asarray(points68) @ m[:, :2].T + m[:, 2] + definition_offset()


def register(frame: np.ndarray, points68: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the frame warped into the 512² study frame, its points there)."""
    from stimuli_gen.frontend.tracker import warp

    m = registration(points68)
    inverse = np.linalg.inv(np.r_[m, [[0, 0, 1]]])[:2]  # study frame → image
    img = warp(frame, inverse, STUDY_SIZE)
    return img, np.asarray(points68) @ m[:, :2].T + m[:, 2]
