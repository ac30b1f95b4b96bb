"""Small renders of faces for the expression classifier, with their 68 landmarks.

The classifier sees a face as 64 × 64 grey levels: any image (a 512² video frame, a 128²
render) is turned grey, cropped to the square where the study camera frames the head
(``CROP``), and area-averaged to that size by ``classifier_input``, the one preprocessing
step for training and inference. Training images are rendered at 128² with
the study camera (the same framing as the stimuli) and reduced the same way. Landmarks are
the posed mesh's landmark vertices as the 512² study camera projects them.

The human-face classifiers see a face framed as real faces are (``face_input``). For the
one that reads our rendered humans, HED's faces are also cropped from their 512² render
(``human_snapshots(faces=True)``), pixel for pixel as from a recording's frame: a large face
is sampled bilinearly, which a crop of the 64² image (box-averaged) does not look like, and
a network fine-tuned on those read our recordings' disgust as anger.
"""

from __future__ import annotations

import numpy as np
from PIL import Image

from emostudy.cache import per_process
from emostudy.parallel import run_jobs
from emostudy.progress import Progress
from stimuli_gen.characters.landmarks import landmark_vertices
from stimuli_gen.render.renderer import Camera, shared_renderer

__all__ = [
    "INPUT_SIZE",
    "classifier_input",
    "face_input",
    "face_inputs",
    "classifier_points",
    "human_snapshots",
    "character_snapshots",
]

INPUT_SIZE = 64
RENDER_SIZE = 128
FACE_RENDER_SIZE = 512  # the study frame, where human faces are cropped from
CROP = (0.14, 0.09, 0.86, 0.81)  # left, top, right, bottom, as fractions of the frame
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
    return np.asarray(
        grey.resize((INPUT_SIZE, INPUT_SIZE), Image.Resampling.BOX, box=box), dtype=np.uint8
    )


# The real-face classifier's framing (FER-2013's: a face detector's box and a margin), in
# units of the face's scale s (the mean of the eye distance and the eye-to-mouth distance
# / 1.03, which holds when the head turns or tilts): a square of side 2.9 s whose centre is
# 0.29 s below the eyes' midpoint, along the face's own axes. Measured on real photos
# against the Haar boxes (+10 px) that fer's pipeline crops (scripts/convert_fer.py).
FACE_SIDE, FACE_DROP = 2.9, 0.29
FACE_NATIVE = 48  # FER-2013's resolution: crops pass through it


def face_input(
    image: np.ndarray, points68: np.ndarray, eyes: np.ndarray | None = None
) -> np.ndarray:
    """The real-face classifier's 64 × 64 grey input: the face of an H × W × 3 (or grey
    H × W) uint8 image, framed by its 68 landmarks (in the image's pixels), rotated
    upright, reduced to 48² and scaled up to 64², as FER-2013's faces were.

    ``eyes`` (2 × 2: the subject's right, then left) are the eye centres when they are
    measured better than by the mean of each eye's contour: the tracker's iris centres
    (:func:`stimuli_gen.frontend.tracker.eye_centres`)."""
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim not in (2, 3):
        raise ValueError(f"expected an H × W (× 3) uint8 image, got {img.shape} {img.dtype}")
    grey = Image.fromarray(img).convert("L") if img.ndim == 3 else Image.fromarray(img)
    pts = np.asarray(points68, dtype=np.float64)
    left, right = (
        (pts[36:42].mean(0), pts[42:48].mean(0))
        if eyes is None
        else np.asarray(eyes, dtype=np.float64)
    )
    mid = (left + right) / 2
    iod = max(float(np.linalg.norm(right - left)), 1e-6)
    scale = (iod + float(np.linalg.norm(pts[48:68].mean(0) - mid)) / 1.03) / 2
    ex = (right - left) / iod
    ey = np.array([-ex[1], ex[0]])
    side = FACE_SIDE * scale
    corner = mid + FACE_DROP * scale * ey - (ex + ey) * side / 2
    step = side / FACE_NATIVE
    # Output pixel (u, v) samples the image at corner + u·step·ex + v·step·ey.
    small = grey.transform(
        (FACE_NATIVE, FACE_NATIVE),
        Image.Transform.AFFINE,
        data=(ex[0] * step, ey[0] * step, corner[0], ex[1] * step, ey[1] * step, corner[1]),
        resample=Image.Resampling.BILINEAR,
    )
    return np.asarray(
        small.resize((INPUT_SIZE, INPUT_SIZE), Image.Resampling.BILINEAR), dtype=np.uint8
    )


def face_inputs(frames, landmarks: np.ndarray, idx, eyes: np.ndarray | None = None) -> np.ndarray:
    """:func:`face_input` of frames ``idx`` (K × 64 × 64): ``frames[i]`` framed by
    ``landmarks[i]`` (and ``eyes[i]``, when given; each in the same image's pixels)."""
    return np.stack(
        [
            face_input(frames[i], landmarks[i], None if eyes is None else eyes[i])
            for i in np.asarray(idx)
        ]
    )


def classifier_points(points512: np.ndarray) -> np.ndarray:
    """Landmarks of the 512² study frame in the 64² classifier input's pixels (the crop
    ``classifier_input`` takes), so that :func:`face_input` can frame a training render."""
    s = INPUT_SIZE / ((CROP[2] - CROP[0]) * 512)
    return (np.asarray(points512, dtype=np.float64) - np.array([CROP[0], CROP[1]]) * 512) * s


def _face(kind: str, key: str):
    """An actor's or a character's face, loaded once per worker."""
    from stimuli_gen.characters.assets_io import character
    from stimuli_gen.humans.identities import identity

    return per_process((kind, key), lambda: identity(key) if kind == "actor" else character(key))


def _render_chunk(job: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Worker: (kind, id, rows…) → (k × 64 × 64 grey images, k × 68 × 2 landmarks, and for
    actors asked for them k × 64 × 64 face inputs cropped from the 512² render, else None)."""
    kind, key = job[0], job[1]
    r = shared_renderer(RENDER_SIZE, samples=0)
    camera = Camera(FACE_RENDER_SIZE)
    face = _face(kind, key)
    mesh = face.mesh
    lm = landmark_vertices(mesh)
    images, points, faces = [], [], []
    if kind == "actor":
        weights, head, with_faces = job[2], job[3], job[4]
        big = shared_renderer(FACE_RENDER_SIZE, samples=0) if with_faces else None
        for w, (yaw, pitch, roll) in zip(weights, head, strict=True):
            targets, joints = face.shapes(w)
            joints.update(headYaw=float(yaw), headPitch=float(pitch), headRoll=float(roll))
            pos = mesh.pose(targets, joints)
            images.append(classifier_input(r.render(pos, mesh.colors, mesh.faces)))
            points.append(camera.project(pos[lm]))
            if big is not None:
                faces.append(face_input(big.render(pos, mesh.colors, mesh.faces), points[-1]))
    else:
        for c in job[2]:
            pos = face.pose(c)
            images.append(classifier_input(r.render(pos, mesh.colors, mesh.faces)))
            points.append(camera.project(pos[lm]))
    return np.stack(images), np.stack(points), np.stack(faces) if faces else None


def _gather(jobs: list[tuple], workers: int | None, progress: Progress | None, desc: str) -> list:
    # One array per output of the jobs, or None for one they do not make.
    out = run_jobs(_render_chunk, jobs, workers, progress, desc)
    return [None if out[0][k] is None else np.concatenate([o[k] for o in out]) for k in range(3)]


def human_snapshots(
    identities: np.ndarray,
    weights: np.ndarray,
    head: np.ndarray,
    workers: int | None = None,
    progress: Progress | None = None,
    desc: str = "human renders",
    faces: bool = False,
) -> tuple[np.ndarray, ...]:
    """Grey 64² images and 68 landmarks of human faces (one row per sample, in order); with
    ``faces``, also their face inputs (``face_input``) cropped from 512² renders, as from a
    recording's frames."""
    jobs = []
    for aid in dict.fromkeys(identities.tolist()):
        rows = np.flatnonzero(identities == aid)
        for s in range(0, len(rows), CHUNK):
            part = rows[s : s + CHUNK]
            jobs.append(("actor", aid, weights[part], head[part], faces, part))
    parts = _gather([j[:5] for j in jobs], workers, progress, desc)
    order = np.concatenate([j[5] for j in jobs])
    out = []
    for a in parts[: 3 if faces else 2]:
        b = np.empty_like(a)
        b[order] = a
        out.append(b)
    return tuple(out)


def character_snapshots(
    cid: str,
    controls: np.ndarray,
    workers: int | None = None,
    progress: Progress | None = None,
    desc: str = "character renders",
) -> tuple[np.ndarray, np.ndarray]:
    """Grey 64² images and 68 landmarks of a character's controller vectors (in order)."""
    jobs = [("character", cid, controls[s : s + CHUNK]) for s in range(0, len(controls), CHUNK)]
    images, points, _ = _gather(jobs, workers, progress, desc)
    return images, points
