"""``emostudy train``: the databases and every network of the two solutions, from seeds.

Steps (paper sections 3–4; our choices in docs/methods.md):

1. HED: labelled human expressions of generated identities, rendered small.
2. CED-3D and CED-2D per character: labelled controller vectors, their renders, landmarks
   and features.
3. The expression classifier: trained on HED, fine-tuned on CED-2D (it reads the
   characters); the human-face classifier: the real-face network of
   ``frontend/models/face_expression.onnx`` fine-tuned on HED (it reads humans).
4. Human → primary pairs by the two-step filter; the 3D expression transfer network
   (eq. 2, and MSE for comparison).
5. Primary → secondary pairs by the two-step filter; one adaptation MLP per secondary,
   trained in parallel.
6. HEVD performances of other actors: CBD (their ARKit weights) and CCVD (what solution 1
   gives for the same frames); the blendshape adaptation network and its frame-by-frame
   variant.
7. An observer classifier for ``stimuli metrics``: another seed, other samples, characters
   only, never used to make stimuli.

Everything is written to a fresh models folder (config.json, metrics.json, the .onnx files),
which replaces the old one only when all steps succeeded.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from emostudy.atomic import atomic_directory, atomic_write_text
from emostudy.parallel import run_jobs
from emostudy.progress import Progress
from emostudy.vocabulary import EMOTIONS
from stimuli_gen.characters.assets_io import character
from stimuli_gen.characters.landmarks import landmark_vertices
from stimuli_gen.humans.arkit import BlendshapeTrack
from stimuli_gen.humans.identities import HED_IDENTITIES, HEVD_ACTORS, hed_samples
from stimuli_gen.humans.performance import generate
from stimuli_gen.methods.base import OUTPUT_FPS, Take
from stimuli_gen.methods.features import FeatureSpace
from stimuli_gen.methods.interpolation import Interpolation
from stimuli_gen.methods.models import Models
from stimuli_gen.render.renderer import Camera
from stimuli_gen.render.snapshots import (
    character_snapshots,
    classifier_points,
    face_input,
    human_snapshots,
)
from stimuli_gen.training.databases import ExpressionDB, ced3d
from stimuli_gen.training.matching import combined_match, js_divergence, two_step_match
from stimuli_gen.training.mlp import MLP

__all__ = ["TrainConfig", "train", "SMALL"]

PRIMARY = "nova"
SECONDARIES = ("tess", "bruno", "kip")


@dataclass(frozen=True)
class TrainConfig:
    seed: int = 0
    hed_per_class: int = 1000
    ced_size: int = 10_000
    test_fraction: float = 0.2
    finetune_per_character: int = 1500
    classifier_epochs: tuple[int, int] = (8, 4)
    human_epochs: int = 8
    # The L2-SP pull toward the real-face weights: higher keeps more of what they read on
    # real faces, lower learns our renders better (docs/methods.md has both numbers).
    human_anchor: float = 0.1
    tracked_map_samples: int = 1500
    observer_per_character: int = 2500
    observer_epochs: int = 6
    top_k: int = 30
    # What solution 1 uses; both are trained and compared (docs/methods.md: why MSE).
    transfer_loss: str = "mse"
    transfer_hidden: tuple[int, ...] = (128, 128)
    transfer_epochs: int = 40
    adapt_hidden: tuple[int, int] = (64, 64)
    adapt_epochs: int = 30
    blend_hidden: tuple[int, int] = (128, 128)
    blend_epochs: int = 30
    history: int = 3
    history_noise: float = 0.03          # SD of the noise on the fed-back controllers (× range)
    keyframe_fps: float = 4.0
    hevd_actors: tuple[str, ...] = HEVD_ACTORS
    hevd_repetitions: int = 2
    combined_weights: tuple[float, ...] = (0.01, 0.1, 1.0)
    workers: int | None = field(default=None, compare=False)


# A configuration small enough for the tests (a minute), same code path.
SMALL = TrainConfig(hed_per_class=40, ced_size=420, finetune_per_character=200,
                    classifier_epochs=(3, 2), human_epochs=1, tracked_map_samples=60,
                    observer_per_character=140,
                    observer_epochs=2,
                    top_k=10, transfer_epochs=5, adapt_epochs=4, blend_epochs=4,
                    hevd_actors=HEVD_ACTORS[:2], hevd_repetitions=1)


def _neutral_landmarks(cid: str) -> np.ndarray:
    ch = character(cid)
    return Camera(512).project(ch.pose({})[landmark_vertices(ch.mesh)])


def _split(n: int, fraction: float) -> np.ndarray:
    """A boolean test mask: the last ``fraction`` of rows (samples are already shuffled)."""
    test = np.zeros(n, dtype=bool)
    test[int(round(n * (1 - fraction))):] = True
    return test


def _controls_error(pred: np.ndarray, true: np.ndarray, lower: np.ndarray,
                    upper: np.ndarray) -> dict:
    """Errors in units of each controller's range: mean squared (the paper's "L2 test
    error" per controller) and RMS."""
    d = (pred - true) / np.maximum(upper - lower, 1e-9)
    return {"mse_per_controller": float(np.mean(d ** 2)), "rmse": float(np.sqrt(np.mean(d ** 2)))}


def _fit_mlp(job: tuple) -> MLP:
    """Worker: (sizes, seed, loss, x, y, epochs, batch, lr, y_range, x_noise) → trained MLP."""
    sizes, seed, loss, x, y, epochs, batch, lr, y_range, x_noise = job
    net = MLP(sizes, seed=seed, loss=loss)
    net.fit(x, y, epochs=epochs, batch=batch, lr=lr, y_range=y_range, x_noise=x_noise)
    return net


def _match_table(q_probs, q_feats, q_labels, c_probs, c_feats, c_labels, cfg) -> list[dict]:
    """Two-step against one-step (combined distance) on held-out queries."""
    rows = []

    def row(name: str, idx: np.ndarray) -> dict:
        js = np.array([js_divergence(p, c_probs[i]) for p, i in zip(q_probs, idx, strict=True)])
        geo = np.linalg.norm(q_feats - c_feats[idx], axis=1)
        return {"method": name, "emotion_agreement": float(np.mean(q_labels == c_labels[idx])),
                "mean_js": float(js.mean()), "mean_geometric_distance": float(geo.mean())}

    rows.append(row(f"two-step (top {cfg.top_k} by JS, then L2)",
                    two_step_match(q_probs, q_feats, c_probs, c_feats, cfg.top_k)))
    rows.append(row("emotion only (JS)", two_step_match(q_probs, q_feats, c_probs, c_feats, 1)))
    rows.append(row("geometry only (L2)",
                    combined_match(q_probs, q_feats, c_probs, c_feats, weight=1e6)))
    for w in cfg.combined_weights:
        rows.append(row(f"one-step JS + {w:g}·L2",
                        combined_match(q_probs, q_feats, c_probs, c_feats, weight=w)))
    return rows


def _history_rows(weights: np.ndarray, controls: np.ndarray, neutral: np.ndarray,
                  history: int) -> np.ndarray:
    """Inputs [w_t, c_{t-1}, …, c_{t-history}] of one take (neutral before the start)."""
    pad = np.vstack([np.tile(neutral, (history, 1)), controls])
    past = [pad[history - k:len(pad) - k] for k in range(1, history + 1)]
    return np.hstack([weights, *past])


def _jitter(controls: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """Mean absolute second difference per frame, in units of each controller's range."""
    c = controls / np.maximum(upper - lower, 1e-9)
    return float(np.mean(np.abs(np.diff(c, n=2, axis=0))))


@dataclass
class _Run:
    """What the steps of one training share: where they write, the settings, what the
    models folder holds so far (``config``) and the metrics."""

    tmp: Path
    cfg: TrainConfig
    progress: Progress | None
    log: Callable[[str], None]
    files: dict
    metrics: dict
    config: dict

    def write_config(self, **extra) -> None:
        atomic_write_text(self.tmp / "config.json", json.dumps({**self.config, **extra}))

    def fit(self, jobs: list[tuple]) -> list[MLP]:
        return run_jobs(_fit_mlp, jobs, self.cfg.workers)


def train(out: str | Path, cfg: TrainConfig = TrainConfig(),
          progress: Progress | None = None, log: Callable[[str], None] = print) -> dict:
    """Build the databases and networks; write the models folder ``out``; return metrics.

    ``progress`` (:mod:`emostudy.progress`) shows the long loops. The steps are the module
    docstring's.
    """
    metrics: dict = {"config": {k: v for k, v in asdict(cfg).items() if k != "workers"}}
    files = {"classifier": "classifier.onnx", "human_classifier": "human_classifier.onnx",
             "observer": "observer.onnx",
             "transfer": f"transfer_{cfg.transfer_loss}.onnx", "transfer_eq2":
             "transfer_eq2.onnx", "transfer_mse": "transfer_mse.onnx",
             "blendshape": "blendshape.onnx", "blendshape_rollout": "blendshape_rollout.onnx",
             "blendshape_frame": "blendshape_frame.onnx",
             **{f"adapt_{c}": f"adapt_{c}.onnx" for c in SECONDARIES}}
    with atomic_directory(out) as tmp:
        run = _Run(tmp, cfg, progress, log, files, metrics,
                   {"schema": "emostudy.models/1", "primary": PRIMARY,
                    "secondaries": list(SECONDARIES), "keyframe_fps": cfg.keyframe_fps,
                    "history": cfg.history, "files": files, "features": {}})
        hed, h_img, h_pts, h_test = _human_set(run)                               # 1
        ced, c_img, c_test = _character_sets(run)                                 # 2
        c_probs = _classifier(run, hed, h_img, h_test, ced, c_img, c_test)         # 3
        h_probs = _human_classifier(run, hed, h_img, h_pts, h_test, c_probs, c_test)
        h_z, c_z = _feature_spaces(run, hed, h_pts, ced)
        _transfer(run, hed, h_probs, h_z, h_test, ced[PRIMARY], c_probs, c_z)       # 4
        _adaptation(run, ced, c_probs, c_z, c_test)                               # 5
        cbd, ccvd, actors = _blendshape_databases(run)                            # 6
        metrics["databases"] = {
            "HED": {"images": len(hed), "identities": len(set(hed.identity))},
            "CED-3D": {c: len(ced[c]) for c in ced},
            "CBD": {"takes": len(cbd), "frames": int(sum(len(w) for w in cbd))},
            "CCVD": {"takes": len(ccvd), "frames": int(sum(len(c) for c in ccvd))}}
        _blendshape_networks(run, cbd, ccvd, actors)
        _observer(run)                                                            # 7
        atomic_write_text(tmp / "config.json", json.dumps(
            {**run.config, "train": metrics["config"]}, indent=1, sort_keys=True) + "\n")
        atomic_write_text(tmp / "metrics.json", json.dumps(metrics, indent=1, sort_keys=True)
                          + "\n")
    return metrics


def _human_set(run: _Run):
    """1. HED: its images, landmarks and the held-out identities."""
    cfg = run.cfg
    hed = hed_samples(cfg.hed_per_class, seed=cfg.seed)
    h_img, h_pts = human_snapshots(hed.identity, hed.weights, hed.head, cfg.workers,
                                   run.progress, "render human set")
    h_test = np.isin(hed.identity, HED_IDENTITIES[-2:])
    run.log(f"HED: {len(hed)} images of {len(set(hed.identity))} identities "
            f"({int(h_test.sum())} held out)")
    return hed, h_img, h_pts, h_test


def _character_sets(run: _Run):
    """2. CED-3D and CED-2D of every character, and the held-out rows."""
    cfg = run.cfg
    ced: dict[str, ExpressionDB] = {}
    c_img: dict[str, np.ndarray] = {}
    for cid in (PRIMARY, *SECONDARIES):
        db = ced3d(character(cid), cfg.ced_size, seed=cfg.seed)
        img, pts = character_snapshots(cid, db.controls, cfg.workers,
                                       run.progress, f"render CED-2D {cid}")
        ced[cid] = ExpressionDB(cid, db.controls, db.labels, db.intensity, pts)
        c_img[cid] = img
    return ced, c_img, _split(cfg.ced_size, cfg.test_fraction)


def _classifier(run: _Run, hed, h_img, h_test, ced, c_img, c_test):
    """3a. The expression classifier (HED, then fine-tuned on CED-2D); its probabilities of
    every character image."""
    from stimuli_gen.training.classifier import export_onnx, train_classifier

    cfg = run.cfg
    fine = np.concatenate([np.flatnonzero(~c_test)[:cfg.finetune_per_character]
                           + k * cfg.ced_size for k in range(len(ced))])
    all_img = np.concatenate([c_img[c] for c in ced])
    all_lab = np.concatenate([ced[c].labels for c in ced])
    net, hist = train_classifier(h_img[~h_test], hed.labels[~h_test], all_img[fine],
                                 all_lab[fine], seed=cfg.seed, epochs=cfg.classifier_epochs,
                                 progress=run.progress)
    export_onnx(net, run.tmp / run.files["classifier"])
    run.write_config()
    models = Models(run.tmp)
    h_probs, _ = models.classifier(h_img)        # for its metrics only
    c_probs = {c: models.classifier(c_img[c])[0] for c in ced}
    run.metrics["classifier"] = {
        "losses": hist,
        "human_test_accuracy": float(np.mean(h_probs[h_test].argmax(1)
                                             == hed.labels[h_test])),
        "character_test_accuracy": {c: float(np.mean(c_probs[c][c_test].argmax(1)
                                                     == ced[c].labels[c_test]))
                                    for c in ced}}
    run.log(f"classifier: human test accuracy "
            f"{run.metrics['classifier']['human_test_accuracy']:.3f}, characters "
            f"{run.metrics['classifier']['character_test_accuracy']}")
    return c_probs


def _human_classifier(run: _Run, hed, h_img, h_pts, h_test, c_probs, c_test) -> np.ndarray:
    """3b. The human-face classifier: the real-face network fine-tuned on HED's training
    identities, framed as real faces; its probabilities of every HED image.

    The two-step filter compares its probabilities with the character classifier's by
    Jensen–Shannon divergence, so both must be as sharp: a softer human reading matches
    ambiguous, weak character expressions (sadness came out neutral). Its softmax gets the
    temperature at which its mean top probability on HED's training images equals the
    character classifier's on CED-2D's."""
    from stimuli_gen.methods.networks import ExpressionClassifier
    from stimuli_gen.render.snapshots import classifier_points, face_input
    from stimuli_gen.training.realface import (
        BASE_MODEL,
        export_onnx,
        finetune,
        sharpness_temperature,
    )

    cfg = run.cfg
    faces = np.stack([face_input(img, classifier_points(p)) for img, p in zip(h_img, h_pts,
                                                                            strict=True)])
    net, losses = finetune(faces[~h_test], hed.labels[~h_test], seed=cfg.seed,
                           epochs=cfg.human_epochs, anchor=cfg.human_anchor,
                           progress=run.progress)
    path = run.tmp / run.files["human_classifier"]
    export_onnx(net, path)
    target = float(np.mean([c_probs[c][~c_test].max(1).mean() for c in c_probs]))
    temperature = sharpness_temperature(ExpressionClassifier(path)(faces[~h_test])[0],
                                        target)
    export_onnx(net, path, temperature)
    run.write_config()
    base_probs, _ = ExpressionClassifier(BASE_MODEL)(faces[h_test])
    h_probs, _ = ExpressionClassifier(path)(faces)
    run.metrics["human_classifier"] = {
        "losses": losses, "anchor": cfg.human_anchor, "temperature": temperature,
        "mean_top_probability": float(h_probs[~h_test].max(1).mean()),
        "character_mean_top_probability": target,
        "hed_test_accuracy": float(np.mean(h_probs[h_test].argmax(1) == hed.labels[h_test])),
        "hed_test_accuracy_before_finetune": float(np.mean(base_probs.argmax(1)
                                                           == hed.labels[h_test]))}
    run.log(f"human-face classifier: HED test accuracy "
            f"{run.metrics['human_classifier']['hed_test_accuracy']:.3f} (before fine-tuning "
            f"{run.metrics['human_classifier']['hed_test_accuracy_before_finetune']:.3f})")
    return h_probs


def _feature_spaces(run: _Run, hed, h_pts, ced):
    """The geometric feature spaces: humans against their mean neutral face, characters
    against their own; the features of every sample."""
    spaces = {"human": FeatureSpace.fit(h_pts, h_pts[hed.labels == 0])}
    for c in ced:
        spaces[c] = FeatureSpace.fit(ced[c].landmarks, _neutral_landmarks(c)[None])
    run.config["features"] = {k: v.to_dict() for k, v in spaces.items()}
    run.config["features"]["human_tracked_map"] = _tracked_map(run, hed, h_pts,
                                                               spaces["human"]).tolist()
    run.write_config()
    return spaces["human"](h_pts), {c: spaces[c](ced[c].landmarks) for c in ced}


def _tracked_map(run: _Run, hed, h_pts, space: FeatureSpace) -> np.ndarray:
    """The map from tracked faces' features to our renders' (``TrackedFeatures``): HED
    images rendered again at 384², tracked, and their features compared with their
    landmark vertices'. Fitted on training identities, measured on the held-out ones."""
    from stimuli_gen.frontend.registration import study_points
    from stimuli_gen.frontend.regressor import tracked_set
    from stimuli_gen.methods.features import fit_tracked_map

    cfg = run.cfg
    test = np.isin(hed.identity, HED_IDENTITIES[-2:])
    rows = np.r_[np.flatnonzero(~test)[:cfg.tracked_map_samples],
                 np.flatnonzero(test)[:cfg.tracked_map_samples // 5]]
    _, marks = tracked_set(hed.identity[rows], hed.weights[rows], hed.head[rows],
                           workers=cfg.workers, progress=run.progress,
                           desc="track human set")
    ok = ~np.isnan(marks).any(axis=(1, 2))
    rows, marks = rows[ok], marks[ok]
    tracked = space(np.stack([study_points(m) for m in marks]))
    rendered = space(h_pts[rows])
    held = test[rows]
    m = fit_tracked_map(tracked[~held], rendered[~held])
    mapped = tracked @ m[:-1] + m[-1]
    run.metrics["tracked_features"] = {
        "images": int(len(rows)), "held_out": int(held.sum()),
        "rms_error_before_map": float(np.sqrt(np.mean((tracked[held] - rendered[held]) ** 2))),
        "rms_error_after_map": float(np.sqrt(np.mean((mapped[held] - rendered[held]) ** 2)))}
    run.log(f"tracked features: {run.metrics['tracked_features']}")
    return m


def _transfer(run: _Run, hed, h_probs, h_z, h_test, p: ExpressionDB, c_probs, c_z) -> None:
    """4. Human → primary pairs by the two-step filter; the transfer networks (eq. 2, MSE)."""
    cfg = run.cfg
    match = two_step_match(h_probs, h_z, c_probs[PRIMARY], c_z[PRIMARY], cfg.top_k)
    run.metrics["matching_human_primary"] = _match_table(
        h_probs[h_test], h_z[h_test], hed.labels[h_test], c_probs[PRIMARY], c_z[PRIMARY],
        p.labels, cfg)
    rig_p = character(PRIMARY).rig
    x_h = np.c_[h_probs, h_z]
    y_h = p.controls[match]
    transfer = {}
    jobs = [((x_h.shape[1], *cfg.transfer_hidden, y_h.shape[1]), cfg.seed, loss,
             x_h[~h_test], y_h[~h_test], cfg.transfer_epochs, 10, 0.01,
             (rig_p.lower, rig_p.upper), None) for loss in ("eq2", "mse")]
    for loss, netm in zip(("eq2", "mse"), run.fit(jobs), strict=True):
        netm.to_onnx(run.tmp / run.files[f"transfer_{loss}"], f"transfer_{loss}")
        pred = np.clip(netm.predict(x_h[h_test]), rig_p.lower, rig_p.upper)
        transfer[loss] = _controls_error(pred, y_h[h_test], rig_p.lower, rig_p.upper)
        # Does the output keep the emotion? The classifier on its render is costly; the
        # nearest CED entry's label is a cheap proxy.
        near = np.argmin(((pred[:, None, :] - p.controls[None, ::7, :]) ** 2).sum(-1), 1)
        transfer[loss]["nearest_ced_label_agreement"] = float(
            np.mean(p.labels[::7][near] == hed.labels[h_test]))
    run.metrics["transfer"] = transfer
    run.log(f"transfer network test errors: {transfer}")


def _adaptation(run: _Run, ced, c_probs, c_z, c_test) -> None:
    """5. Primary → secondary pairs by the two-step filter; one adaptation MLP each."""
    cfg, p = run.cfg, ced[PRIMARY]
    jobs, pairs = [], {}
    for c in SECONDARIES:
        pairs[c] = two_step_match(c_probs[PRIMARY], c_z[PRIMARY], c_probs[c], c_z[c],
                                  cfg.top_k)
        rig = character(c).rig
        jobs.append(((p.controls.shape[1], *cfg.adapt_hidden, len(rig.names)), cfg.seed,
                     "mse", p.controls[~c_test], ced[c].controls[pairs[c]][~c_test],
                     cfg.adapt_epochs, 10, 0.01, None, None))
    run.metrics["matching_primary_secondary"] = {
        c: _match_table(c_probs[PRIMARY][c_test], c_z[PRIMARY][c_test], p.labels[c_test],
                        c_probs[c], c_z[c], ced[c].labels, cfg)[0] for c in SECONDARIES}
    adapt = {}
    for c, netm in zip(SECONDARIES, run.fit(jobs), strict=True):
        netm.to_onnx(run.tmp / run.files[f"adapt_{c}"], f"adapt_{c}")
        rig = character(c).rig
        pred = np.clip(netm.predict(p.controls[c_test]), rig.lower, rig.upper)
        adapt[c] = _controls_error(pred, ced[c].controls[pairs[c]][c_test], rig.lower,
                                   rig.upper)
    run.metrics["adaptation"] = adapt
    run.log(f"adaptation test errors: {adapt}")


def _blendshape_databases(run: _Run):
    """6a. HEVD performances of other actors: CBD (their ARKit weights at the output rate)
    and CCVD (Interpolation's primary controllers for the same takes)."""
    cfg = run.cfg
    models = Models(run.tmp)          # now with the transfer and adaptation networks
    interp = Interpolation(models, keyframe_fps=cfg.keyframe_fps)
    takes = [generate(a, e, "normal", rep, cfg.seed) for a in cfg.hevd_actors
             for e in EMOTIONS for rep in range(1, cfg.hevd_repetitions + 1)]
    key_jobs = [(perf, interp.keyframes(_take(perf, None, None))) for perf in takes]
    ids = np.concatenate([[perf.actor] * len(idx) for perf, idx in key_jobs])
    kw = np.concatenate([perf.weights[idx] for perf, idx in key_jobs])
    kh = np.concatenate([perf.head[idx] for perf, idx in key_jobs])
    k_img, k_pts = human_snapshots(ids, kw, kh, cfg.workers,
                                   run.progress, "render HEVD keyframes")
    k_img = np.stack([face_input(img, classifier_points(p)) for img, p in zip(k_img, k_pts,
                                                                            strict=True)])
    cbd, ccvd, actors = [], [], []
    start = 0
    for perf, idx in key_jobs:
        sl = slice(start, start + len(idx))
        start += len(idx)
        grey, pts = k_img[sl], k_pts[sl]
        lm = np.zeros((len(perf.weights), 68, 2))
        lm[idx] = pts
        take = _take(perf, lambda i, g=grey, ix=idx: g[np.searchsorted(ix, i)], lm)
        ccvd.append(interp.run(take)[PRIMARY])
        cbd.append(BlendshapeTrack(perf.weights, perf.fps).resample(OUTPUT_FPS).weights)
        actors.append(perf.actor)
    return cbd, ccvd, actors


def _blendshape_networks(run: _Run, cbd, ccvd, actors) -> None:
    """6b. The blendshape adaptation network (with its rollout graph) and the
    frame-by-frame variant, trained on every HEVD actor but the last, tested on it."""
    from stimuli_gen.methods.blendshape import Blendshape

    cfg, tmp, files = run.cfg, run.tmp, run.files
    rig_p = character(PRIMARY).rig
    test_actor = cfg.hevd_actors[-1]
    neutral = rig_p.vector({})
    span = rig_p.upper - rig_p.lower
    train_rows = [k for k, a in enumerate(actors) if a != test_actor]
    x_ar = np.vstack([_history_rows(cbd[k], ccvd[k], neutral, cfg.history)
                      for k in train_rows])
    x_fr = np.vstack([cbd[k] for k in train_rows])
    y_bs = np.vstack([ccvd[k] for k in train_rows])
    noise = np.r_[np.zeros(52), np.tile(span * cfg.history_noise, cfg.history)]
    jobs = [((x_ar.shape[1], *cfg.blend_hidden, y_bs.shape[1]), cfg.seed, "mse", x_ar, y_bs,
             cfg.blend_epochs, 10, 0.01, None, noise),
            ((52, *cfg.blend_hidden, y_bs.shape[1]), cfg.seed, "mse", x_fr, y_bs,
             cfg.blend_epochs, 10, 0.01, None, None)]
    ar, fr = run.fit(jobs)
    ar.to_onnx(tmp / files["blendshape"], "blendshape")
    ar.to_onnx_rollout(tmp / files["blendshape_rollout"], cfg.history, rig_p.lower,
                       rig_p.upper, neutral, "blendshape_rollout")
    fr.to_onnx(tmp / files["blendshape_frame"], "blendshape_frame")
    models = Models(tmp)
    bs_ar, bs_fr = Blendshape(models, history=True), Blendshape(models, history=False)
    res = {"autoregressive": [], "frame_by_frame": [], "ccvd": []}
    err = {"autoregressive": [], "frame_by_frame": []}
    for k in (k for k, a in enumerate(actors) if a == test_actor):
        roll = bs_ar.primary_controls(cbd[k])
        frame = bs_fr.primary_controls(cbd[k])
        res["autoregressive"].append(_jitter(roll, rig_p.lower, rig_p.upper))
        res["frame_by_frame"].append(_jitter(frame, rig_p.lower, rig_p.upper))
        res["ccvd"].append(_jitter(ccvd[k], rig_p.lower, rig_p.upper))
        err["autoregressive"].append(_controls_error(roll, ccvd[k], rig_p.lower,
                                                     rig_p.upper)["rmse"])
        err["frame_by_frame"].append(_controls_error(frame, ccvd[k], rig_p.lower,
                                                     rig_p.upper)["rmse"])
    run.metrics["blendshape"] = {
        "test_actor": test_actor,
        "jitter_mean_abs_second_difference": {k: float(np.mean(v)) for k, v in res.items()},
        "rmse_vs_ccvd": {k: float(np.mean(v)) for k, v in err.items()}}
    run.log(f"blendshape: {run.metrics['blendshape']}")


def _observer(run: _Run) -> None:
    """7. The observer classifier: another seed, other samples, characters only."""
    from stimuli_gen.methods.networks import ExpressionClassifier
    from stimuli_gen.training.classifier import export_onnx, train_observer

    cfg = run.cfg
    o_img, o_lab = [], []
    for c in (PRIMARY, *SECONDARIES):
        db = ced3d(character(c), cfg.observer_per_character, seed=cfg.seed + 1000)
        img, _ = character_snapshots(c, db.controls, cfg.workers,
                                     run.progress, f"render observer set {c}")
        o_img.append(img)
        o_lab.append(db.labels)
    o_img, o_lab = np.concatenate(o_img), np.concatenate(o_lab)
    o_test = np.random.default_rng(cfg.seed).random(len(o_lab)) < cfg.test_fraction
    obs = train_observer(o_img[~o_test], o_lab[~o_test], seed=cfg.seed + 1,
                         epochs=cfg.observer_epochs, progress=run.progress)
    export_onnx(obs, run.tmp / run.files["observer"])
    o_probs, _ = ExpressionClassifier(run.tmp / run.files["observer"])(o_img[o_test])
    run.metrics["observer"] = {"test_accuracy": float(np.mean(o_probs.argmax(1)
                                                               == o_lab[o_test])),
                               "images": int(len(o_lab))}


def _take(perf, inputs, landmarks) -> Take:
    return Take(perf.weights, landmarks if landmarks is not None else
                np.zeros((len(perf.weights), 68, 2)), inputs, perf.fps,
                f"{perf.actor}-{perf.emotion}-{perf.intensity}-{perf.repetition}")
