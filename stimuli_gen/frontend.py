"""From real video to a take: tracked landmarks → ARKit-52 weights, frame by frame.

No PyPI package ships a blendshape model, so :class:`ArkitRegressor` is ours: an MLP from
the face mesh's 468 points (aligned: centred between the eyes, eyes level, scaled by their
distance) to the 52 weights. It is trained on renders of the project's generated human
identities, where the true weights are known, *through the tracker* (so it learns from
the points the tracker really gives), and tested on the four stimulus actors, whom it never
saw (``emostudy train --frontend``; docs/frontend.md has its errors).

:func:`track_frames` runs the tracker over a video with the dropped-face policy: a frame
without a face holds the last weights for ``hold_s`` seconds, then they fall linearly to
neutral over ``fade_s``; ``Tracked.found`` records which frames had a face.

>>> tracked = track_frames(frames, fps=30.0)           # doctest: +SKIP
>>> tracked.weights.shape, tracked.landmarks.shape     # doctest: +SKIP
((105, 52), (105, 68, 2))
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from stimuli_gen.tracker import TRACKER_DIR, FaceTracker, to68

__all__ = ["ArkitRegressor", "Tracked", "face_features", "track_frames", "train_regressor",
           "REGRESSOR_FILE", "register", "registration", "tracked_take", "mean_frontal_face"]

REGRESSOR_FILE = "arkit_regressor.onnx"
STUDY_SIZE = 512                   # the frame the pipeline's landmarks are in
RIGHT_EYE, LEFT_EYE = 33, 263      # outer eye corners in the face mesh
HOLD_S, FADE_S = 0.5, 0.25         # the dropped-face policy: hold, then fade to neutral
NEUTRAL_FRAMES = 5                 # a take's first tracked frames: its neutral reference


def face_features(points: np.ndarray) -> np.ndarray:
    """(468, 3) tracked points → 1404 numbers independent of where the face is in the
    picture, its size and its in-plane tilt."""
    p = np.asarray(points, dtype=np.float64)
    r, left = p[RIGHT_EYE, :2], p[LEFT_EYE, :2]
    d = left - r
    iod = float(np.hypot(*d))
    c, s = d / iod
    rot = np.array([[c, s], [-s, c]])
    xy = (p[:, :2] - (r + left) / 2) @ rot.T / iod
    z = (p[:, 2] - p[:, 2].mean()) / iod
    return np.concatenate([xy.ravel(), z])


class ArkitRegressor:
    """Tracked points → 52 ARKit weights in [0, 1], in onnxruntime.

    The network reads a face *relative to that person's neutral face* (features minus the
    reference's), as the paper's features are read against the neutral face: what a face
    looks like at rest differs more between people (and between our stylised faces and real
    ones) than what an expression changes. The reference is the first frames of a take
    (takes start neutral, as RAVDESS's do); without one, the training faces' mean neutral.
    """

    def __init__(self, folder: str | Path = TRACKER_DIR):
        from stimuli_gen.mlp import OnnxModel

        path = Path(folder) / REGRESSOR_FILE
        meta = Path(folder) / "arkit_regressor.json"
        if not path.is_file() or not meta.is_file():
            raise FileNotFoundError(f"{path}: no blendshape regressor; run "
                                    "`emostudy train --frontend`")
        self.model = OnnxModel(path)
        self.mean_neutral = np.asarray(json.loads(meta.read_text(encoding="utf-8"))
                                       ["mean_neutral_features"], dtype=np.float64)

    def __call__(self, points: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        """(468, 3) or (N, 468, 3) points → (52,) or (N, 52) weights; ``reference``: the
        features (:func:`face_features`) of this person's neutral face."""
        pts = np.asarray(points)
        x = np.stack([face_features(p) for p in pts.reshape(-1, 468, 3)])
        return self.from_features(x, reference)[0] if pts.ndim == 2 else \
            self.from_features(x, reference)

    def from_features(self, x: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        ref = self.mean_neutral if reference is None else reference
        return np.clip(self.model((np.atleast_2d(x) - ref).astype(np.float32)), 0.0, 1.0)


def neutral_reference(features: np.ndarray, n: int = NEUTRAL_FRAMES) -> np.ndarray:
    """A take's neutral reference: the median of its first ``n`` tracked frames' features
    (a blink among them does not move it)."""
    return np.median(np.atleast_2d(features)[:n], axis=0)


@dataclass
class Tracked:
    weights: np.ndarray      # T × 52
    landmarks: np.ndarray    # T × 68 × 2 (held like the weights where no face was found)
    found: np.ndarray        # T, bool: a face was tracked in this frame
    fps: float


def track_frames(frames, fps: float, tracker: FaceTracker | None = None,
                 regressor: ArkitRegressor | None = None, hold_s: float = HOLD_S,
                 fade_s: float = FADE_S, progress: Callable | None = None,
                 reference: str = "first") -> Tracked:
    """Track each frame (an iterable of H × W × 3 uint8) and estimate its weights, against
    the take's first frames as its neutral (``reference="first"``) or the training faces'
    mean neutral (``"mean"``, for a single photo)."""
    tracker = tracker or FaceTracker()
    regressor = regressor or ArkitRegressor()
    faces = []
    face = None
    for frame in progress(frames) if progress else frames:
        face = tracker.step(np.asarray(frame), face)
        faces.append(face)
    found = np.array([f is not None for f in faces])
    if not found.any():
        raise ValueError("no face found in any frame")
    feats = np.stack([face_features(f.points) for f in faces if f is not None])
    ref = neutral_reference(feats) if reference == "first" else None
    est = iter(regressor.from_features(feats, ref))
    weights = [next(est) if f is not None else None for f in faces]
    marks = [to68(f.points) if f is not None else None for f in faces]
    return Tracked(*_fill_gaps(weights, marks, fps, hold_s, fade_s), found, fps)


def _fill_gaps(weights: list, marks: list, fps: float, hold_s: float, fade_s: float):
    """The dropped-face policy: hold the last face, then fade its weights to neutral (the
    landmarks stay where the face was last seen). Frames before the first face take the
    first face's landmarks and neutral weights."""
    first = next(k for k, w in enumerate(weights) if w is not None)
    w_out, m_out = [], []
    last_w, last_m, since = np.zeros(52), marks[first], 0
    for w, m in zip(weights, marks, strict=True):
        if w is not None:
            last_w, last_m, since = w, m, 0
            w_out.append(w)
            m_out.append(m)
            continue
        since += 1
        w_out.append(last_w * kept(since / fps, hold_s, fade_s))
        m_out.append(last_m)
    return np.stack(w_out), np.stack(m_out)


def kept(seconds_without_face: float, hold_s: float = HOLD_S, fade_s: float = FADE_S
         ) -> float:
    """How much of the last face is kept that long after it was lost: all of it for
    ``hold_s``, then linearly less, none after ``hold_s + fade_s``."""
    t = seconds_without_face - hold_s
    if t <= 0:
        return 1.0
    return max(0.0, 1.0 - t / fade_s) if fade_s > 0 else 0.0


# -- training ---------------------------------------------------------------------------
def _render_and_track(job: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Worker: render identity ``aid`` with each row's weights and head pose at ``size``²
    and track it → (features or NaN rows, 68 tracked points or NaN)."""
    from stimuli_gen.humans import identity
    from stimuli_gen.render import shared_renderer

    aid, weights, head, size = job
    face = identity(aid)
    r = shared_renderer(size, samples=4)
    tracker = _worker_tracker()
    feats, marks = [], []
    for w, (yaw, pitch, roll) in zip(weights, head, strict=True):
        targets, joints = face.shapes(w)
        joints.update(headYaw=float(yaw), headPitch=float(pitch), headRoll=float(roll))
        img = r.render(face.mesh.pose(targets, joints), face.mesh.colors, face.mesh.faces)
        found = tracker.find(img)
        if found is None:
            feats.append(np.full(1404, np.nan))
            marks.append(np.full((68, 2), np.nan))
        else:
            feats.append(face_features(found.points))
            marks.append(to68(found.points))
    return np.stack(feats), np.stack(marks)


_TRACKER: list = []


def _worker_tracker() -> FaceTracker:
    if not _TRACKER:
        _TRACKER.append(FaceTracker())
    return _TRACKER[0]


def tracked_set(identities, weights, head, size: int = 384, workers: int | None = None,
                progress: Callable | None = None, chunk: int = 50):
    """Features and tracked 68 points of renders of ``identities`` (one per row)."""
    from emostudy.parallel import run_jobs

    ids = np.asarray(identities)
    jobs = []
    for aid in sorted(set(ids.tolist())):
        rows = np.flatnonzero(ids == aid)
        for s in range(0, len(rows), chunk):
            part = rows[s:s + chunk]
            jobs.append((part, (aid, weights[part], head[part], size)))
    out = run_jobs(_render_and_track, [j for _, j in jobs], workers, progress)
    feats = np.full((len(ids), 1404), np.nan)
    marks = np.full((len(ids), 68, 2), np.nan)
    for (rows, _), (f, m) in zip(jobs, out, strict=True):
        feats[rows], marks[rows] = f, m
    return feats, marks


def train_regressor(out: str | Path = TRACKER_DIR, n_per_class: int = 400, n_test: int = 40,
                    epochs: int = 60, lr: float = 0.001, seed: int = 0,
                    workers: int | None = None,
                    progress: Callable | None = None) -> dict:
    """Train on generated identities, test on the stimulus actors; write the ONNX model and
    ``arkit_regressor.json`` (its settings and errors). Returns the metrics."""
    from emostudy._io import atomic_write_text
    from emostudy.protocol import EMOTIONS
    from stimuli_gen.arkit import ARKIT_52
    from stimuli_gen.characters import ACTOR_IDS
    from stimuli_gen.humans import HED_IDENTITIES, HEVD_ACTORS, hed_samples
    from stimuli_gen.mlp import MLP

    def bar(desc):
        return None if progress is None else (lambda stream, total: progress(stream, desc,
                                                                            total))

    train_ids = HED_IDENTITIES + HEVD_ACTORS
    tr = hed_samples(n_per_class, train_ids, seed=seed + 101)
    te = hed_samples(n_test, ACTOR_IDS, seed=seed + 202)
    x, _ = tracked_set(tr.identity, tr.weights, tr.head, workers=workers,
                       progress=bar("frontend: train renders"))
    xt, _ = tracked_set(te.identity, te.weights, te.head, workers=workers,
                        progress=bar("frontend: test renders"))
    # Each identity's neutral face, frontal: the reference its expressions are read against.
    ids = sorted(set(train_ids) | set(ACTOR_IDS))
    xn, _ = tracked_set(np.array(ids), np.zeros((len(ids), 52)), np.zeros((len(ids), 3)),
                        workers=workers)
    if np.isnan(xn).any():
        raise RuntimeError("the tracker lost a neutral training face")
    neutral = dict(zip(ids, xn, strict=True))
    x = x - np.stack([neutral[i] for i in tr.identity])
    mean_neutral = xn[[ids.index(i) for i in train_ids]].mean(0)
    ok, okt = ~np.isnan(x).any(1), ~np.isnan(xt).any(1)
    net = MLP((x.shape[1], 256, 128, 52), seed=seed)
    # 1404 inputs: the paper's rate of 0.01 diverges here.
    net.fit(x[ok], tr.weights[ok], epochs=epochs, batch=10, lr=lr)
    own = xt[okt] - np.stack([neutral[i] for i in te.identity[okt]])
    pred = np.clip(net.predict(own), 0, 1)
    pred_mean_ref = np.clip(net.predict(xt[okt] - mean_neutral), 0, 1)
    true = te.weights[okt]
    mae = np.abs(pred - true).mean(0)
    base = np.abs(true.mean(0) - true).mean(0)          # always guessing the mean
    per_emotion = {EMOTIONS[k]: float(np.abs(pred - true)[te.labels[okt] == k].mean())
                   for k in range(len(EMOTIONS))}
    out = Path(out)
    net.to_onnx(out / REGRESSOR_FILE, "arkit_regressor")
    metrics = {
        "schema": "emostudy.frontend-metrics/1", "seed": seed, "epochs": epochs, "lr": lr,
        "train": {"identities": list(train_ids), "renders": int(len(x)),
                  "tracked": int(ok.sum())},
        "test": {"identities": list(ACTOR_IDS), "renders": int(len(xt)),
                 "tracked": int(okt.sum())},
        "mae": float(mae.mean()), "mae_guessing_the_mean": float(base.mean()),
        "mae_against_the_mean_neutral": float(np.abs(pred_mean_ref - true).mean()),
        "mae_per_blendshape": {n: round(float(v), 4) for n, v in zip(ARKIT_52, mae,
                                                                     strict=True)},
        "mae_per_emotion": {k: round(v, 4) for k, v in per_emotion.items()},
        "mean_neutral_features": [round(float(v), 6) for v in mean_neutral],
    }
    atomic_write_text(out / "arkit_regressor.json", json.dumps(metrics, indent=1) + "\n")
    return metrics


# -- registration and takes -------------------------------------------------------------
@lru_cache(maxsize=1)
def mean_frontal_face() -> np.ndarray:
    """The 68 points of the mean frontal face, in the 512² study frame: the tracker's points
    on the four actors' neutral faces as the study camera renders them (the framing the
    classifier was trained on, in the tracker's own definition of each point)."""
    from stimuli_gen.assets_io import actor
    from stimuli_gen.characters import ACTOR_IDS
    from stimuli_gen.render import Renderer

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
    from stimuli_gen.landmarks import SUBSET_49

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
    from stimuli_gen.tracker import warp

    m = registration(points68)
    inverse = np.linalg.inv(np.r_[m, [[0, 0, 1]]])[:2]      # study frame → image
    img = warp(frame, inverse, STUDY_SIZE)
    return img, np.asarray(points68) @ m[:, :2].T + m[:, 2]


def tracked_take(frames: np.ndarray, fps: float, name: str = "",
                 tracker: FaceTracker | None = None, regressor: ArkitRegressor | None = None,
                 progress: Callable | None = None, reference: str = "first"):
    """A :class:`stimuli_gen.solutions.Take` from video frames of a real face: weights from
    the regressor, landmarks and classifier inputs registered to the mean frontal face.
    Returns (take, found per frame)."""
    from stimuli_gen.snapshots import classifier_input
    from stimuli_gen.solutions import Take

    tracked = track_frames(frames, fps, tracker, regressor, progress=progress,
                           reference=reference)
    mats = [registration(p) for p in tracked.landmarks]
    landmarks = np.stack([p @ m[:, :2].T + m[:, 2] for p, m in zip(tracked.landmarks, mats,
                                                                 strict=True)])

    def inputs(idx) -> np.ndarray:
        # Only the frames asked for (Interpolation's keyframes) are warped.
        return np.stack([classifier_input(register(frames[i], tracked.landmarks[i])[0])
                         for i in np.asarray(idx)])

    return Take(tracked.weights, landmarks, inputs, fps, name), tracked.found
