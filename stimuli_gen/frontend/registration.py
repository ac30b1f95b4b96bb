"""Registration: a real face's frame and points mapped onto the mean frontal face of the
512² study frame, where the classifier and the features were trained."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from stimuli_gen.frontend.tracker import FaceTracker, to68

__all__ = ["STUDY_SIZE", "mean_frontal_face", "registration", "register"]

STUDY_SIZE = 512                   # the frame the pipeline's landmarks are in


@lru_cache(maxsize=1)
def mean_frontal_face() -> np.ndarray:
    """The 68 points of the mean frontal face, in the 512² study frame: the tracker's points
    on the four actors' neutral faces as the study camera renders them (the framing the
    classifier was trained on, in the tracker's own definition of each point)."""
    from stimuli_gen.characters.assets_io import actor
    from stimuli_gen.characters.catalog import ACTOR_IDS
    from stimuli_gen.render.renderer import Renderer

    r = Renderer(STUDY_SIZE)
    tracker = FaceTracker()
    pts = []
    for aid in ACTOR_IDS:
        a = actor(aid)
        face = tracker.find(r.render(a.mesh.positions, a.mesh.colors, a.mesh.faces))
        if face is None:
            raise RuntimeError(f"the tracker finds no face on actor {aid}'s neutral render")
        pts.append(to68(face.points))
    return np.mean(pts, axis=0)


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


def register(frame: np.ndarray, points68: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the frame warped into the 512² study frame, its points there)."""
    from stimuli_gen.frontend.tracker import warp

    m = registration(points68)
    inverse = np.linalg.inv(np.r_[m, [[0, 0, 1]]])[:2]      # study frame → image
    img = warp(frame, inverse, STUDY_SIZE)
    return img, np.asarray(points68) @ m[:, :2].T + m[:, 2]
