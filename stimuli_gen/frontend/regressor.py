"""The ARKit-52 blendshape regressor: tracked face-mesh points → 52 weights.

No PyPI package ships a blendshape model, so :class:`ArkitRegressor` is ours: an MLP from
the face mesh's 468 points (aligned: centred between the eyes, eyes level, scaled by their
distance) to the 52 weights. It is trained on renders of the project's generated human
identities, where the true weights are known, *through the tracker* (so it learns from
the points the tracker really gives), and tested on the four stimulus actors, whom it never
saw (``emostudy train --frontend``; docs/frontend.md has its errors).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from emostudy.cache import per_process
from emostudy.progress import Progress
from stimuli_gen.frontend.tracker import TRACKER_DIR, FaceTracker, to68

__all__ = ["ArkitRegressor", "face_features", "neutral_reference", "train_regressor",
           "REGRESSOR_FILE", "NEUTRAL_FRAMES"]

REGRESSOR_FILE = "arkit_regressor.onnx"
RIGHT_EYE, LEFT_EYE = 33, 263      # outer eye corners in the face mesh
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
        from stimuli_gen.methods.networks import OnnxModel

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


# -- training ---------------------------------------------------------------------------
def _render_and_track(job: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Worker: render identity ``aid`` with each row's weights and head pose at ``size``²
    and track it → (features or NaN rows, 68 tracked points or NaN)."""
    from stimuli_gen.humans.identities import identity
    from stimuli_gen.render.renderer import shared_renderer

    aid, weights, head, size = job
    face = identity(aid)
    r = shared_renderer(size, samples=4)
    tracker = per_process("face-tracker", FaceTracker)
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


def tracked_set(identities, weights, head, size: int = 384, workers: int | None = None,
                progress: Progress | None = None, desc: str = "renders",
                chunk: int = 50):
    """Features and tracked 68 points of renders of ``identities`` (one per row)."""
    from emostudy.parallel import run_jobs

    ids = np.asarray(identities)
    jobs = []
    for aid in sorted(set(ids.tolist())):
        rows = np.flatnonzero(ids == aid)
        for s in range(0, len(rows), chunk):
            part = rows[s:s + chunk]
            jobs.append((part, (aid, weights[part], head[part], size)))
    out = run_jobs(_render_and_track, [j for _, j in jobs], workers, progress, desc)
    feats = np.full((len(ids), 1404), np.nan)
    marks = np.full((len(ids), 68, 2), np.nan)
    for (rows, _), (f, m) in zip(jobs, out, strict=True):
        feats[rows], marks[rows] = f, m
    return feats, marks


def train_regressor(out: str | Path = TRACKER_DIR, n_per_class: int = 400, n_test: int = 40,
                    epochs: int = 60, lr: float = 0.001, seed: int = 0,
                    workers: int | None = None,
                    progress: Progress | None = None) -> dict:
    """Train on generated identities, test on the stimulus actors; write the ONNX model and
    ``arkit_regressor.json`` (its settings and errors). Returns the metrics."""
    from emostudy.atomic import atomic_write_text
    from emostudy.vocabulary import EMOTIONS
    from stimuli_gen.characters.catalog import ACTOR_IDS
    from stimuli_gen.humans.arkit import ARKIT_52
    from stimuli_gen.humans.identities import HED_IDENTITIES, HEVD_ACTORS, hed_samples
    from stimuli_gen.training.mlp import MLP

    train_ids = HED_IDENTITIES + HEVD_ACTORS
    tr = hed_samples(n_per_class, train_ids, seed=seed + 101)
    te = hed_samples(n_test, ACTOR_IDS, seed=seed + 202)
    x, _ = tracked_set(tr.identity, tr.weights, tr.head, workers=workers,
                       progress=progress, desc="frontend: train renders")
    xt, _ = tracked_set(te.identity, te.weights, te.head, workers=workers,
                        progress=progress, desc="frontend: test renders")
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
