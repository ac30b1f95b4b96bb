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
6. HEVD performances of other actors: CBD (their ARKit weights, clean and made to look
   like real captures) and CCVD (what solution 1 gives for the same frames); the blendshape
   adaptation network (trained on its own rollouts too) and its frame-by-frame variant.
   ``retrain_blendshape`` runs this step alone on an existing models folder.
7. An observer classifier for ``stimuli metrics``: another seed, other samples, characters
   only, never used to make stimuli.

Everything is written to a fresh models folder (config.json, metrics.json, the .onnx files),
which replaces the old one only when all steps succeeded.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from emostudy.atomic import atomic_directory, atomic_write_text
from emostudy.parallel import run_jobs
from emostudy.progress import Progress
from emostudy.seeds import rng_for
from emostudy.vocabulary import EMOTIONS
from stimuli_gen.characters.assets_io import character
from stimuli_gen.characters.landmarks import landmark_vertices
from stimuli_gen.humans.arkit import GAZE, BlendshapeTrack
from stimuli_gen.humans.identities import HED_IDENTITIES, HEVD_ACTORS, hed_samples
from stimuli_gen.humans.performance import generate, random_expression, random_face
from stimuli_gen.methods.base import OUTPUT_FPS, Take
from stimuli_gen.methods.features import FeatureSpace
from stimuli_gen.methods.interpolation import Interpolation
from stimuli_gen.methods.models import Models
from stimuli_gen.render.renderer import Camera
from stimuli_gen.render.snapshots import (
    character_snapshots,
    human_snapshots,
)
from stimuli_gen.training.databases import ExpressionDB, ced3d
from stimuli_gen.training.matching import combined_match, js_divergence, two_step_match
from stimuli_gen.training.mlp import MLP

__all__ = ["TrainConfig", "train", "retrain_blendshape", "SMALL"]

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
    # The same network fine-tuned for our rendered humans (recordings, CBD keyframes), read
    # from 512² renders as the recordings are; real faces keep the one above. It never
    # reads a real face, so nothing pulls it toward the real-face weights.
    render_anchor: float = 0.0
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
    blend_lr: float = 0.005
    history: int = 3
    # Off in the committed models (docs/methods.md, "Tried on 2026-12-15 and not adopted").
    input_window: int = 0                # earlier ARKit frames the autoregressive net sees
    # Weight of the rollout's second difference in the loss: 0.3 in the committed networks
    # since the evening of 2026-12-18 (docs/methods.md, "A smoothness term that now holds").
    smoothness: float = 0.3
    history_noise: float = 0.01          # SD of the noise on the fed-back controllers (× range)
    weights_noise: float = 0.5           # SD of the noise on its ARKit inputs (× their SD)
    capture_copies: int = 3              # capture-like versions of each CBD take
    # Versions of each HEVD take with regions of the face left out (capture.partial), each
    # with Interpolation's CCVD of its own render and one capture-like version
    # (docs/methods.md, "Faces that show part of a prototype").
    region_versions: int = 2
    region_drop: float = 0.8             # the highest rate at which a region is left out
    # Versions of each take with regions from another emotion's take of the same actor
    # (capture.mixed), each with its own CCVD, as the region versions
    # (docs/methods.md, "Faces that mix prototypes, and faces that are none").
    mix_versions: int = 2
    # Versions of each take whose expression is random action units
    # (performance.random_expression), each with its own CCVD (the same section).
    free_versions: int = 1
    # Versions of each take in which idle weights move along with the expression
    # (capture.coactive), each with its own CCVD, as the region versions. With them, the
    # capture-like versions no longer add such weights under the clean take's target: a
    # face that moves them is another face to the teacher. 0: the capture-like versions
    # add them. Off, and gaze_input on: tried on 2026-12-22, no real face gained
    # (docs/methods.md, "co-moving weights the teacher sees, and no gaze").
    coactive_versions: int = 0
    # Whether the Blendshape network reads where the eyes look (ARKit's eyeLook…): if not,
    # it reads them as 0 in training and at run time (config.json's gaze_input).
    gaze_input: bool = True
    # Still faces (performance.random_face) held for held_frames frames from the first, as
    # a photo is, on the HEVD actors in turn, each read by the teacher from its render and
    # by the front end. Off: tried on 2026-12-22, it moved no real face (docs/methods.md,
    # "Still faces held from the first frame").
    held_faces: int = 0
    held_frames: int = 24
    rollout_rounds: int = 5              # rounds of training on the network's own rollouts
    rollout_epochs: int = 14
    rollout_lr_decay: float = 0.6        # round r trains at blend_lr × decay^r (1: off)
    # Then epochs of backpropagation through its whole rollouts (MLP.fit_rollout), Adam at
    # this rate falling to 0 (docs/methods.md, "Trained through its rollouts"; 0: off).
    rollout_bptt_epochs: int = 10
    rollout_bptt_lr: float = 1e-3
    # The autoregressive network learns what the frame-by-frame one leaves of CCVD, that
    # network's output added to its own (docs/methods.md, "over the frame-by-frame").
    blend_skip: bool = False
    # Both Blendshape networks' loss: an expectile about the neutral pose (MLP.tau; 0.5: the
    # square loss). Above 0.5, a face shown nearer rest than CCVD costs more than one shown
    # further from it. Tried at 0.8 on 2026-12-24, not adopted (docs/methods.md). With it,
    # the smoothed targets of the DAgger rounds (_smooth_targets) are exact for 0.5 only.
    # Not with blend_skip (MLP refuses the two together).
    blend_tau: float = 0.5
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
                    capture_copies=1, region_versions=1, held_faces=12, rollout_rounds=1,
                    rollout_epochs=1, rollout_bptt_epochs=1, hevd_actors=HEVD_ACTORS[:2],
                    hevd_repetitions=1)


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
    """Worker: (sizes, seed, loss, x, y, epochs, batch, lr, y_range, x_noise[, fields])
    → trained MLP; ``fields`` are more of the MLP's own (a skip network, an expectile)."""
    sizes, seed, loss, x, y, epochs, batch, lr, y_range, x_noise, *fields = job
    net = MLP(sizes, seed=seed, loss=loss, **(fields[0] if fields else {}))
    net.fit(x, y, epochs=epochs, batch=batch, lr=lr, y_range=y_range, x_noise=x_noise)
    return net


def match_quality(q_probs, q_feats, q_labels, c_probs, c_feats, c_labels, idx: np.ndarray,
                  name: str) -> dict:
    """How well queries paired with candidates ``idx`` agree: the emotion label, the
    Jensen–Shannon divergence of their probabilities, the geometric distance."""
    js = np.array([js_divergence(p, c_probs[i]) for p, i in zip(q_probs, idx, strict=True)])
    geo = np.linalg.norm(q_feats - c_feats[idx], axis=1)
    return {"method": name, "emotion_agreement": float(np.mean(q_labels == c_labels[idx])),
            "mean_js": float(js.mean()), "mean_geometric_distance": float(geo.mean())}


def _match_table(q_probs, q_feats, q_labels, c_probs, c_feats, c_labels, cfg) -> list[dict]:
    """Two-step against one-step (combined distance) on held-out queries."""
    def row(name: str, idx: np.ndarray) -> dict:
        return match_quality(q_probs, q_feats, q_labels, c_probs, c_feats, c_labels, idx, name)

    rows = [row(f"two-step (top {cfg.top_k} by JS, then L2)",
                two_step_match(q_probs, q_feats, c_probs, c_feats, cfg.top_k)),
            row("emotion only (JS)", two_step_match(q_probs, q_feats, c_probs, c_feats, 1)),
            row("geometry only (L2)",
                combined_match(q_probs, q_feats, c_probs, c_feats, weight=1e6))]
    for w in cfg.combined_weights:
        rows.append(row(f"one-step JS + {w:g}·L2",
                        combined_match(q_probs, q_feats, c_probs, c_feats, weight=w)))
    return rows


def _input_window(weights: np.ndarray, window: int) -> np.ndarray:
    """[w_t, w_{t-1}, …, w_{t-window}] per frame of one take (T × W, or K × T × W for K
    takes); before the first frame, the first frame stands for the earlier ones."""
    first = weights[..., :1, :]
    pad = np.concatenate([np.repeat(first, window, axis=-2), weights], axis=-2)
    n = weights.shape[-2]
    return np.concatenate([pad[..., window - k:window - k + n, :] for k in range(window + 1)],
                          axis=-1)


def _history_rows(weights: np.ndarray, controls: np.ndarray, neutral: np.ndarray,
                  history: int, window: int = 0) -> np.ndarray:
    """Inputs [w_t, …, w_{t-window}, c_{t-1}, …, c_{t-history}] of one take (neutral
    before the start)."""
    pad = np.vstack([np.tile(neutral, (history, 1)), controls])
    past = [pad[history - k:len(pad) - k] for k in range(1, history + 1)]
    return np.hstack([_input_window(weights, window), *past])


def _smooth_targets(x: np.ndarray, y: np.ndarray, n_weights: int, smoothness: float
                    ) -> np.ndarray:
    """Targets for rows ``x`` = [weights…, c_{t-1}, c_{t-2}, …] that add the output's second
    difference to the square loss: ‖ŷ − y‖² + λ‖ŷ − (2c_{t-1} − c_{t-2})‖² is, up to a
    constant and a factor, ‖ŷ − (y + λ(2c_{t-1} − c_{t-2})) / (1 + λ)‖². With the rollout's
    own outputs as c, that is the jitter of the sequence it rolls out."""
    if not smoothness:
        return y
    m = y.shape[1]
    if x.shape[1] < n_weights + 2 * m:
        raise ValueError("smoothness needs a history of at least two frames")
    c1, c2 = x[:, n_weights:n_weights + m], x[:, n_weights + m:n_weights + 2 * m]
    return (y + smoothness * (2 * c1 - c2)) / (1 + smoothness)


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
             "rendered_human_classifier": "human_classifier_renders.onnx",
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
        hed, h_img, h_pts, h_faces, h_test = _human_set(run)                      # 1
        ced, c_img, c_test = _character_sets(run)                                 # 2
        c_probs = _classifier(run, hed, h_img, h_test, ced, c_img, c_test)         # 3
        h_probs = _human_classifiers(run, hed, h_img, h_pts, h_faces, h_test, c_probs,
                                     c_test)
        h_z, c_z = _feature_spaces(run, hed, h_pts, ced)
        _transfer(run, hed, h_probs, h_z, h_test, ced[PRIMARY], c_probs, c_z)       # 4
        _adaptation(run, ced, c_probs, c_z, c_test)                               # 5
        metrics["databases"] = {
            "HED": {"images": len(hed), "identities": len(set(hed.identity))},
            "CED-3D": {c: len(ced[c]) for c in ced}}
        _blendshape_step(run)                                                     # 6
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
    h_img, h_pts, h_faces = human_snapshots(hed.identity, hed.weights, hed.head, cfg.workers,
                                            run.progress, "render human set", faces=True)
    h_test = np.isin(hed.identity, HED_IDENTITIES[-2:])
    run.log(f"HED: {len(hed)} images of {len(set(hed.identity))} identities "
            f"({int(h_test.sum())} held out)")
    return hed, h_img, h_pts, h_faces, h_test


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


def _human_classifiers(run: _Run, hed, h_img, h_pts, h_faces, h_test, c_probs, c_test
                       ) -> np.ndarray:
    """3b. The human-face classifiers: the real-face network fine-tuned on HED's training
    identities twice, for real faces and for our rendered ones; the rendered one's
    probabilities of every HED image (the HED is renders).

    One small network cannot read both well (docs/methods.md): fine-tuned on our renders as
    a recording shows them (512², sampled as real faces are), it loses real faces; framed
    from the 64² image, it keeps them but reads our recordings' disgust as anger. So real
    faces (tracked: videos, photos, the camera) are read by the first, our renders by the
    second.

    The two-step filter compares the human reading with the character classifier's by
    Jensen–Shannon divergence, so both must be as sharp: a softer human reading matches
    ambiguous, weak character expressions (sadness came out neutral). Each softmax gets the
    temperature at which its mean top probability on HED's training images equals the
    character classifier's on CED-2D's."""
    from stimuli_gen.render.snapshots import classifier_points, face_input

    target = float(np.mean([c_probs[c][~c_test].max(1).mean() for c in c_probs]))
    real = np.stack([face_input(img, classifier_points(p)) for img, p in zip(h_img, h_pts,
                                                                           strict=True)])
    _fine_tune_human(run, "human_classifier", real, hed, h_test, target, run.cfg.human_anchor)
    return _fine_tune_human(run, "rendered_human_classifier", h_faces, hed, h_test, target,
                            run.cfg.render_anchor)


def _fine_tune_human(run: _Run, name: str, faces, hed, h_test, target: float,
                     anchor: float) -> np.ndarray:
    """One human-face classifier (``run.files[name]``) fine-tuned on HED's training faces
    ``faces``, its temperature and metrics; its probabilities of every HED face."""
    from stimuli_gen.methods.networks import ExpressionClassifier
    from stimuli_gen.training.realface import (
        BASE_MODEL,
        export_onnx,
        finetune,
        sharpness_temperature,
    )

    cfg = run.cfg
    net, losses = finetune(faces[~h_test], hed.labels[~h_test], seed=cfg.seed,
                           epochs=cfg.human_epochs, anchor=anchor, progress=run.progress)
    path = run.tmp / run.files[name]
    export_onnx(net, path)
    temperature = sharpness_temperature(ExpressionClassifier(path)(faces[~h_test])[0],
                                        target)
    export_onnx(net, path, temperature)
    run.write_config()
    base_probs, _ = ExpressionClassifier(BASE_MODEL)(faces[h_test])
    h_probs, _ = ExpressionClassifier(path)(faces)
    m = run.metrics[name] = {
        "losses": losses, "anchor": anchor, "temperature": temperature,
        "mean_top_probability": float(h_probs[~h_test].max(1).mean()),
        "character_mean_top_probability": target,
        "hed_test_accuracy": float(np.mean(h_probs[h_test].argmax(1) == hed.labels[h_test])),
        "hed_test_accuracy_before_finetune": float(np.mean(base_probs.argmax(1)
                                                           == hed.labels[h_test]))}
    run.log(f"{name.replace('_', ' ')}: HED test accuracy {m['hed_test_accuracy']:.3f} "
            f"(before fine-tuning {m['hed_test_accuracy_before_finetune']:.3f})")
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
    from stimuli_gen.frontend.tracked_renders import tracked_set
    from stimuli_gen.frontend.tracker import to68
    from stimuli_gen.methods.features import fit_tracked_map

    cfg = run.cfg
    test = np.isin(hed.identity, HED_IDENTITIES[-2:])
    rows = np.r_[np.flatnonzero(~test)[:cfg.tracked_map_samples],
                 np.flatnonzero(test)[:cfg.tracked_map_samples // 5]]
    points = tracked_set(hed.identity[rows], hed.weights[rows], hed.head[rows],
                         workers=cfg.workers, progress=run.progress, desc="track human set")
    marks = np.stack([to68(p) for p in points])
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
    """6a. HEVD performances of other actors: CBD (their ARKit weights at the output rate,
    and what the front end reads from their renders) and CCVD (Interpolation's primary
    controllers for the same takes). Then ``region_versions`` versions of each take with
    regions of the face left out, ``mix_versions`` with regions from another emotion's
    take of the same actor, ``free_versions`` with random action units and
    ``coactive_versions`` with idle weights moving along, rendered and read by
    Interpolation as the takes are: their CCVD is the teacher's own reading of a face that
    shows part of a prototype, parts of two, or more than one. The front end's reading of
    those is ``None`` (not made: tracking is the step's costliest part)."""
    from stimuli_gen.humans.capture import coactive, load_stats, mixed, partial

    cfg = run.cfg
    stats = load_stats()
    models = Models(run.tmp)          # now with the transfer and adaptation networks
    interp = Interpolation(models, keyframe_fps=cfg.keyframe_fps)
    takes = [generate(a, e, "normal", rep, cfg.seed) for a in cfg.hevd_actors
             for e in EMOTIONS for rep in range(1, cfg.hevd_repetitions + 1)]
    names = [_take(perf, None, None).name for perf in takes]
    regions = [(replace(perf, weights=partial(perf.weights, rng_for(
                    "regions", cfg.seed, name, r), cfg.region_drop)), f"{name}-regions{r}")
               for perf, name in zip(takes, names, strict=True)
               for r in range(cfg.region_versions)]
    by_key = {(p.actor, p.emotion, p.repetition): p for p in takes}
    for perf, name in zip(takes, names, strict=True):
        for m in range(cfg.mix_versions):
            rng = rng_for("mix", cfg.seed, name, m)
            other = rng.choice([e for e in EMOTIONS if e not in (perf.emotion, "neutral")])
            donor = by_key[(perf.actor, other, perf.repetition)]
            regions.append((replace(perf, weights=mixed(perf.weights, donor.weights, rng)),
                            f"{name}-mix{m}"))
        for f in range(cfg.free_versions):
            face = random_expression(rng_for("free", cfg.seed, name, f))
            regions.append((generate(perf.actor, perf.emotion, perf.intensity,
                                     perf.repetition, cfg.seed, apex=face), f"{name}-free{f}"))
        for c in range(cfg.coactive_versions):
            moved = coactive(perf.weights, perf.fps, rng_for("coactive", cfg.seed, name, c),
                             stats)
            regions.append((replace(perf, weights=moved), f"{name}-coactive{c}"))
    performed = len(takes)
    takes += [perf for perf, _ in regions]
    names += [name for _, name in regions]
    ccvd = teacher_controls(interp, takes, cfg.workers, run.progress)
    cbd = [BlendshapeTrack(perf.weights, perf.fps).resample(OUTPUT_FPS).weights
           for perf in takes]
    actors = [perf.actor for perf in takes]
    read = _front_end_readings(run, takes[:performed], cbd[:performed])
    return cbd, ccvd, actors, names, read + [None] * (len(takes) - performed)


@dataclass(frozen=True)
class HeldFaces:
    """Still faces for the Blendshape network: N × 52 ARKit weights on ``actors``, what
    the teacher gives each (N × M primary controllers) and what the front end reads from
    its render (N × 52; ``found`` False where it found no face)."""
    actors: np.ndarray
    weights: np.ndarray
    ccvd: np.ndarray
    read: np.ndarray
    found: np.ndarray


def _held_faces(run: _Run) -> HeldFaces:
    """6a. ``held_faces`` still faces (:func:`random_face`, each with a person's resting
    levels, gain and asymmetry) on the HEVD actors in turn, each at a small seeded head
    pose: Interpolation reads each from its one render (a face held still gives the same
    keyframe throughout, so this is the CCVD of the held take), and the front end reads
    its render as it reads a take's."""
    from stimuli_gen.frontend.blendshapes import FaceBlendshapes
    from stimuli_gen.frontend.tracked_renders import tracked_set
    from stimuli_gen.humans.capture import load_stats, realistic

    cfg = run.cfg
    n = cfg.held_faces
    actors = np.array([cfg.hevd_actors[i % len(cfg.hevd_actors)] for i in range(n)])
    stats = load_stats()
    # each face as a person shows it: their resting levels, gain and asymmetry (the first
    # frame of a 2 s capture-like version), which the teacher then sees in the render
    weights = np.array([realistic(np.repeat(random_face(rng)[None], 48, 0), OUTPUT_FPS, rng,
                                  stats)[0]
                        for rng in (rng_for("held", cfg.seed, i) for i in range(n))])
    head = rng_for("held head", cfg.seed).uniform(-0.05, 0.05, (n, 3))
    interp = Interpolation(Models(run.tmp), keyframe_fps=cfg.keyframe_fps)
    _, pts, img = human_snapshots(actors, weights, head, cfg.workers, run.progress,
                                  "render held faces", faces=True)
    ccvd = interp.primary_controls(img, pts)
    points = tracked_set(actors, weights, head, workers=cfg.workers, progress=run.progress,
                         desc="track held faces")
    found = ~np.isnan(points).any(axis=(1, 2))
    read = np.zeros_like(weights)
    if found.any():
        read[found] = FaceBlendshapes()(points[found])
    return HeldFaces(actors, weights, ccvd, read, found)


def teacher_controls(interp: Interpolation, takes: list, workers: int | None = None,
                     progress: Progress | None = None) -> list[np.ndarray]:
    """CCVD: the primary's controllers that solution 1 (``interp``) gives each generated
    performance, from its keyframes rendered on the performer and cropped as a
    recording's frames are."""
    key_jobs = [(perf, interp.keyframes(_take(perf, None, None))) for perf in takes]
    ids = np.concatenate([[perf.actor] * len(idx) for perf, idx in key_jobs])
    kw = np.concatenate([perf.weights[idx] for perf, idx in key_jobs])
    kh = np.concatenate([perf.head[idx] for perf, idx in key_jobs])
    _, k_pts, k_img = human_snapshots(ids, kw, kh, workers, progress,
                                      "render HEVD keyframes", faces=True)
    ccvd, start = [], 0
    for perf, idx in key_jobs:
        sl = slice(start, start + len(idx))
        start += len(idx)
        grey, pts = k_img[sl], k_pts[sl]
        lm = np.zeros((len(perf.weights), 68, 2))
        lm[idx] = pts
        take = _take(perf, lambda i, g=grey, ix=idx: g[np.searchsorted(ix, i)], lm)
        ccvd.append(interp.run(take)[PRIMARY])
    return ccvd


def _front_end_readings(run: _Run, takes, cbd: list[np.ndarray]) -> list[np.ndarray]:
    """What the front end (MediaPipe's mesh and blendshape network) reads from each take
    rendered at the output rate: the paper's CBD is a tracker's reading of the HEVD
    videos, not the performers' true weights, and a user's video reaches the network
    through this reader. A frame where no face is found keeps the last reading."""
    from stimuli_gen.frontend.blendshapes import FaceBlendshapes
    from stimuli_gen.frontend.tracked_renders import tracked_set

    heads = []
    for perf, w in zip(takes, cbd, strict=True):
        t_in = np.arange(len(perf.head)) / perf.fps
        t_out = np.arange(len(w)) / OUTPUT_FPS
        heads.append(np.stack([np.interp(t_out, t_in, perf.head[:, j]) for j in range(3)], 1))
    ids = np.concatenate([[perf.actor] * len(w) for perf, w in zip(takes, cbd, strict=True)])
    points = tracked_set(ids, np.vstack(cbd), np.vstack(heads), workers=run.cfg.workers,
                         progress=run.progress, desc="track HEVD takes")
    net = FaceBlendshapes()
    read = np.zeros((len(points), 52))
    found = ~np.isnan(points).any(axis=(1, 2))
    read[found] = net(points[found])
    out, start = [], 0
    for w in cbd:
        r, ok = read[start:start + len(w)], found[start:start + len(w)]
        start += len(w)
        for i in range(len(r)):          # hold the last reading where no face was found
            if not ok[i]:
                r[i] = r[i - 1] if i else 0.0
        out.append(r)
    run.metrics["front_end_readings"] = {"frames": int(len(points)),
                                         "without_a_face": int((~found).sum())}
    return out


def _capture_like(cbd: list[np.ndarray], names: list[str], copies: int, seed: int,
                  co_moving: bool = True) -> list[list[np.ndarray]]:
    """For each take, ``copies`` capture-like versions of its clean weights
    (:func:`stimuli_gen.humans.capture.realistic`, the measured statistics), seeded by the
    take's name."""
    from stimuli_gen.humans.capture import load_stats, realistic

    stats = load_stats()
    return [[realistic(w, OUTPUT_FPS, rng_for("cbd", seed, name, c), stats, co_moving)
             for c in range(copies)] for w, name in zip(cbd, names, strict=True)]


def _without_gaze(weights: np.ndarray) -> np.ndarray:
    w = np.array(weights, dtype=float)
    w[:, list(GAZE)] = 0.0
    return w


def _rollout(net: MLP, weights: np.ndarray, history: int, neutral: np.ndarray,
             lower: np.ndarray, upper: np.ndarray, window: int = 0) -> np.ndarray:
    """The network run on its own outputs, as ``blendshape_rollout.onnx`` runs it, for K
    takes of one length at once: K × T × 52 weights → K × T × M controllers."""
    k, t = weights.shape[:2]
    inputs = _input_window(weights, window)
    past = [np.tile(neutral, (k, 1))] * history
    out = np.empty((k, t, len(neutral)))
    for i in range(t):
        y = np.clip(net.predict(np.hstack([inputs[:, i], *past])), lower, upper)
        out[:, i] = y
        past = [y, *past[:-1]]
    return out


def _by_length(seqs: list[np.ndarray]) -> list[np.ndarray]:
    """The indices of ``seqs`` in groups of one length (the takes, the held faces), in
    order of first appearance: rollouts run a group at once."""
    groups: dict[int, list[int]] = {}
    for k, x in enumerate(seqs):
        groups.setdefault(len(x), []).append(k)
    return [np.array(g) for g in groups.values()]


def _blendshape_networks(run: _Run, cbd, ccvd, actors, names, read,
                         held: HeldFaces | None = None) -> None:
    """6b. The blendshape adaptation network (with its rollout graph) and the
    frame-by-frame variant, trained on every HEVD actor but the last, tested on it.

    Both learn from each take's true weights and the front end's reading of its render,
    each also in ``capture_copies`` capture-like versions (the same CCVD targets: the same
    performance, another person and device), and from the region versions of 6a (their
    ``read`` is ``None``), each with its own CCVD and one capture-like version. The
    autoregressive network sees the ARKit weights of this frame and of ``input_window``
    earlier ones. It is first trained with teacher forcing (noise on the fed-back
    history), then for ``rollout_rounds`` rounds on its own rollouts: each round runs it on
    every training take, adds the inputs it really sees ([w_t, …, its own last outputs])
    with CCVD_t as their target, and goes on training (DAgger), so that it learns to come
    back from its own errors instead of drifting from CCVD. Its loss can also weigh the
    second difference of what it rolls out (``smoothness``; :func:`_smooth_targets`).
    Last, ``rollout_bptt_epochs`` epochs train it through its whole rollouts, the loss of
    the rolled-out sequence against CCVD with the same smoothness (:meth:`MLP.fit_rollout`).
    The ``held`` faces of the training actors join every stage as takes of
    ``held_frames`` frames that hold one face from the first: its true weights, one
    capture-like version of them and the front end's reading, each with the teacher's
    reading as the target throughout.
    """
    from stimuli_gen.methods.blendshape import Blendshape

    cfg, tmp, files = run.cfg, run.tmp, run.files
    rig_p = character(PRIMARY).rig
    test_actor = cfg.hevd_actors[-1]
    neutral = rig_p.vector({})
    lo, hi = rig_p.lower, rig_p.upper
    performed = [k for k, r in enumerate(read) if r is not None]    # not region versions
    region = [k for k, r in enumerate(read) if r is None]
    co_moving = cfg.coactive_versions == 0       # else the coactive versions show them
    versions = dict(zip(performed, _capture_like([cbd[k] for k in performed],
                                                 [names[k] for k in performed],
                                                 cfg.capture_copies, cfg.seed, co_moving),
                        strict=True))
    versions.update(zip(region, _capture_like([cbd[k] for k in region],
                                              [names[k] for k in region], 1, cfg.seed,
                                              co_moving), strict=True))
    read_versions = dict(zip(performed, _capture_like(
        [read[k] for k in performed], [f"{names[k]}-read" for k in performed],
        cfg.capture_copies, cfg.seed, co_moving), strict=True))

    def take_versions(k: int) -> list[np.ndarray]:
        extra = [] if read[k] is None else [read[k], *read_versions[k]]
        return [cbd[k], *versions[k], *extra]

    train_rows = [k for k, a in enumerate(actors) if a != test_actor]
    inputs = [w for k in train_rows for w in take_versions(k)]
    targets = [ccvd[k] for k in train_rows for _ in take_versions(k)]
    if held is not None and len(held.actors):
        t_held = cfg.held_frames
        still = [np.repeat(w[None], t_held, 0) for w in held.weights]
        like = _capture_like(still, [f"held{i}" for i in range(len(still))], 1, cfg.seed)
        for i in np.flatnonzero(held.actors != test_actor):
            faces = [still[i], like[i][0]] + ([np.repeat(held.read[i][None], t_held, 0)]
                                              if held.found[i] else [])
            inputs += faces
            targets += [np.repeat(held.ccvd[i][None], t_held, 0)] * len(faces)
    if not cfg.gaze_input:                    # as Blendshape reads them at run time
        inputs = [_without_gaze(w) for w in inputs]
    x_ar = np.vstack([_history_rows(w, c, neutral, cfg.history, cfg.input_window)
                      for w, c in zip(inputs, targets, strict=True)])
    x_fr, y_bs = np.vstack(inputs), np.vstack(targets)
    # Noise on the ARKit inputs is relative to each weight's spread (some barely move).
    noise = np.r_[np.tile(x_fr.std(0) * cfg.weights_noise, 1 + cfg.input_window),
                  np.tile((hi - lo) * cfg.history_noise, cfg.history)]
    n_w = x_fr.shape[1] * (1 + cfg.input_window)          # the ARKit inputs of a row
    y_ar = _smooth_targets(x_ar, y_bs, n_w, cfg.smoothness)
    expectile = {"tau": cfg.blend_tau, "neutral": neutral}
    ar_job = ((x_ar.shape[1], *cfg.blend_hidden, y_bs.shape[1]), cfg.seed, "mse", x_ar, y_ar,
              cfg.blend_epochs, 10, cfg.blend_lr, None, noise, expectile)
    fr_job = ((52, *cfg.blend_hidden, y_bs.shape[1]), cfg.seed, "mse", x_fr, y_bs,
              cfg.blend_epochs, 10, cfg.blend_lr, None, None, expectile)
    if cfg.blend_skip:              # the frame-by-frame network first: it is a part of ar
        (fr,) = run.fit([fr_job])
        (ar,) = run.fit([(*ar_job[:-1], {**expectile, "skip": fr})])
    else:
        ar, fr = run.fit([ar_job, fr_job])
    x_seen, y_seen = [x_ar], [y_ar]
    groups = _by_length(inputs)                 # the takes; the held faces
    w_groups = [np.stack([inputs[k] for k in g]) for g in groups]
    for r in range(1, cfg.rollout_rounds + 1):
        own: list[np.ndarray] = [np.empty(0)] * len(inputs)
        for g, w in zip(groups, w_groups, strict=True):
            for k, o in zip(g, _rollout(ar, w, cfg.history, neutral, lo, hi,
                                        cfg.input_window), strict=True):
                own[k] = o
        x_seen.append(np.vstack([_history_rows(w, o, neutral, cfg.history, cfg.input_window)
                                 for w, o in zip(inputs, own, strict=True)]))
        y_seen.append(_smooth_targets(x_seen[-1], y_bs, n_w, cfg.smoothness))
        run.log(f"blendshape rollout round {r}: RMS against CCVD "
                f"{_controls_error(np.vstack(own), y_bs, lo, hi)['rmse']:.4f}")
        ar.fit(np.vstack(x_seen), np.vstack(y_seen), epochs=cfg.rollout_epochs,
               lr=cfg.blend_lr * cfg.rollout_lr_decay ** r, x_noise=noise, resume=r)
    if cfg.rollout_bptt_epochs:
        loss = ar.fit_rollout([_input_window(w, cfg.input_window) for w in w_groups],
                              [np.stack([targets[k] for k in g]) for g in groups],
                              cfg.history, neutral, lo, hi, cfg.rollout_bptt_epochs,
                              cfg.rollout_bptt_lr, smoothness=cfg.smoothness,
                              progress=run.progress)
        run.log(f"blendshape through its rollouts: loss {loss[0]:.4f} -> {loss[-1]:.4f}")
    ar.to_onnx(tmp / files["blendshape"], "blendshape")
    ar.to_onnx_rollout(tmp / files["blendshape_rollout"], cfg.history, lo, hi, neutral,
                       "blendshape_rollout", cfg.input_window)
    fr.to_onnx(tmp / files["blendshape_frame"], "blendshape_frame")
    run.config.update(history=cfg.history, input_window=cfg.input_window,
                      gaze_input=cfg.gaze_input)
    run.write_config()
    models = Models(tmp)
    variants = {"autoregressive": Blendshape(models, history=True),
                "frame_by_frame": Blendshape(models, history=False)}
    test = [k for k in performed if actors[k] == test_actor]
    result = {"test_actor": test_actor, "capture_copies": cfg.capture_copies,
              "region_versions": cfg.region_versions, "mix_versions": cfg.mix_versions,
              "free_versions": cfg.free_versions, "held_faces": cfg.held_faces,
              "coactive_versions": cfg.coactive_versions, "gaze_input": cfg.gaze_input,
              "rollout_rounds": cfg.rollout_rounds,
              "rollout_bptt_epochs": cfg.rollout_bptt_epochs}
    kinds = [("clean", [(cbd[k], ccvd[k]) for k in test]),
             ("capture_like", [(versions[k][0], ccvd[k]) for k in test]),
             ("front_end", [(read[k], ccvd[k]) for k in test])]
    if held is not None and (held.actors == test_actor).any():
        t_held, i_test = cfg.held_frames, np.flatnonzero(held.actors == test_actor)
        kinds += [(f"held_{kind}", [(np.repeat(w[i][None], t_held, 0),
                                     np.repeat(held.ccvd[i][None], t_held, 0))
                                    for i in i_test if ok[i]])
                  for kind, w, ok in (("clean", held.weights, np.ones(len(held.found), bool)),
                                      ("front_end", held.read, held.found))]
    for kind, takes in kinds:
        jit = {"ccvd": float(np.mean([_jitter(c, lo, hi) for _, c in takes]))}
        err = {}
        for name, method in variants.items():
            out = [(method.primary_controls(w), c) for w, c in takes]
            jit[name] = float(np.mean([_jitter(o, lo, hi) for o, _ in out]))
            err[name] = float(np.mean([_controls_error(o, c, lo, hi)["rmse"] for o, c in out]))
        result[kind] = {"jitter_mean_abs_second_difference": jit, "rmse_vs_ccvd": err}
    run.metrics["blendshape"] = result
    run.log(f"blendshape: {result}")


def retrain_blendshape(out: str | Path, cfg: TrainConfig = TrainConfig(),
                       progress: Progress | None = None,
                       log: Callable[[str], None] = print) -> dict:
    """Step 6 alone, on an existing models folder ``out``: CBD and CCVD again (CCVD from the
    folder's own Interpolation), then the blendshape networks; the folder's other files
    are kept as they are. Returns the folder's updated metrics."""
    out = Path(out)
    for f in ("config.json", "metrics.json"):
        if not (out / f).is_file():
            raise FileNotFoundError(f"{out / f}: not a models folder (run emostudy train)")
    metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    config = json.loads((out / "config.json").read_text(encoding="utf-8"))
    with atomic_directory(out) as tmp:
        for f in out.iterdir():
            if f.is_file():
                shutil.copy2(f, tmp / f.name)
        run = _Run(tmp, cfg, progress, log, config["files"], metrics, config)
        _blendshape_step(run)
        config["train"] = {**config.get("train", {}),
                           **{k: v for k, v in asdict(cfg).items() if k != "workers"}}
        metrics["config"] = config["train"]
        atomic_write_text(tmp / "config.json", json.dumps(config, indent=1, sort_keys=True)
                          + "\n")
        atomic_write_text(tmp / "metrics.json", json.dumps(metrics, indent=1, sort_keys=True)
                          + "\n")
    return metrics


def _blendshape_step(run: _Run) -> None:
    """6. CBD and CCVD, then the blendshape networks."""
    cbd, ccvd, actors, names, read = _blendshape_databases(run)
    held = _held_faces(run) if run.cfg.held_faces else None
    n = sum(r is not None for r in read)          # the takes as performed, then regions
    run.metrics.setdefault("databases", {}).update({
        "CBD": {"takes": n, "frames": int(sum(len(w) for w in cbd[:n])),
                "versions_per_take": 2 * (1 + run.cfg.capture_copies),
                "region_versions": n * run.cfg.region_versions,
                "mix_versions": n * run.cfg.mix_versions,
                "free_versions": n * run.cfg.free_versions,
                "coactive_versions": n * run.cfg.coactive_versions,
                "held_faces": run.cfg.held_faces,
                "held_faces_without_a_face": 0 if held is None else int((~held.found).sum())},
        "CCVD": {"takes": n, "frames": int(sum(len(c) for c in ccvd[:n]))}})
    _blendshape_networks(run, cbd, ccvd, actors, names, read, held)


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
