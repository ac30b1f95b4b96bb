"""Small renders of faces for the expression classifier, with their 68 landmarks.

The classifier sees a face as 64 × 64 grey levels: any image (a 512² video frame, a 128²
render) is turned grey, cropped to the square where the study camera frames the head
(``CROP``), and area-averaged to that size by ``classifier_input``, the one preprocessing
step for training and inference. Training images are rendered at 128² with
the study camera (the same framing as the stimuli) and reduced the same way. Landmarks are
the posed mesh's landmark vertices as the 512² study camera projects them.
"""

from __future__ import annotations

import numpy as np
from PIL import Image

from emostudy.cache import per_process
from emostudy.parallel import run_jobs
from emostudy.progress import Progress
from stimuli_gen.characters.landmarks import landmark_vertices
from stimuli_gen.render.renderer import Camera, shared_renderer

__all__ = ["INPUT_SIZE", "classifier_input", "human_snapshots", "character_snapshots"]

INPUT_SIZE = 64
RENDER_SIZE = 128
CROP = (0.14, 0.09, 0.86, 0.81)     # left, top, right, bottom, as fractions of the frame
CHUNK = 200


def classifier_input(image: np.ndarray) -> np.ndarray:
    """An H × W × 3 uint8 image (or a batch of them) as 64 × 64 uint8 grey levels."""
    img = np.asarray(image)
    if img.ndim == 4:
        return np.stack([classifier_input(i) for i in img])
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ValueError(f"expected an H × W × 3 uint8 image, got {img.shape} {img.dtype}")
    grey = Image.fromarray(img).convert("L")
    h, w = img.shape[:2]
    box = (CROP[0] * w, CROP[1] * h, CROP[2] * w, CROP[3] * h)
    return np.asarray(grey.resize((INPUT_SIZE, INPUT_SIZE), Image.BOX, box=box),
                      dtype=np.uint8)


def _face(kind: str, key: str):
    """An actor's or a character's face, loaded once per worker."""
    from stimuli_gen.characters.assets_io import character
    from stimuli_gen.humans.identities import identity

    return per_process((kind, key), lambda: identity(key) if kind == "actor" else character(key))


def _render_chunk(job: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Worker: (kind, id, rows…) → (k × 64 × 64 grey images, k × 68 × 2 landmarks)."""
    kind, key = job[0], job[1]
    r = shared_renderer(RENDER_SIZE, samples=0)
    camera = Camera(512)
    face = _face(kind, key)
    mesh = face.mesh
    lm = landmark_vertices(mesh)
    images, points = [], []
    if kind == "actor":
        weights, head = job[2], job[3]
        for w, (yaw, pitch, roll) in zip(weights, head, strict=True):
            targets, joints = face.shapes(w)
            joints.update(headYaw=float(yaw), headPitch=float(pitch), headRoll=float(roll))
            pos = mesh.pose(targets, joints)
            images.append(classifier_input(r.render(pos, mesh.colors, mesh.faces)))
            points.append(camera.project(pos[lm]))
    else:
        for c in job[2]:
            pos = face.pose(c)
            images.append(classifier_input(r.render(pos, mesh.colors, mesh.faces)))
            points.append(camera.project(pos[lm]))
    return np.stack(images), np.stack(points)


def _gather(jobs: list[tuple], workers: int | None, progress: Progress | None, desc: str
            ) -> tuple[np.ndarray, np.ndarray]:
    out = run_jobs(_render_chunk, jobs, workers, progress, desc)
    return np.concatenate([o[0] for o in out]), np.concatenate([o[1] for o in out])


def human_snapshots(identities: np.ndarray, weights: np.ndarray, head: np.ndarray,
                    workers: int | None = None, progress: Progress | None = None,
                    desc: str = "human renders") -> tuple[np.ndarray, np.ndarray]:
    """Grey 64² images and 68 landmarks of human faces (one row per sample, in order)."""
    jobs = []
    for aid in dict.fromkeys(identities.tolist()):
        rows = np.flatnonzero(identities == aid)
        for s in range(0, len(rows), CHUNK):
            part = rows[s:s + CHUNK]
            jobs.append(("actor", aid, weights[part], head[part], part))
    images, points = _gather([j[:4] for j in jobs], workers, progress, desc)
    order = np.concatenate([j[4] for j in jobs])
    out_i, out_p = np.empty_like(images), np.empty_like(points)
    out_i[order], out_p[order] = images, points
    return out_i, out_p


def character_snapshots(cid: str, controls: np.ndarray, workers: int | None = None,
                        progress: Progress | None = None, desc: str = "character renders"
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Grey 64² images and 68 landmarks of a character's controller vectors (in order)."""
    jobs = [("character", cid, controls[s:s + CHUNK]) for s in range(0, len(controls), CHUNK)]
    return _gather(jobs, workers, progress, desc)
