"""Step 3. The expression classifier, the human-face classifiers and the geometric feature
spaces.

3a. The expression classifier: trained on HED, fine-tuned on CED-2D (paper 3.2: it reads
    the characters).
3b. The human-face classifiers: the real-face network fine-tuned on HED's training
    identities twice, for real faces and for our rendered ones.
3c. The feature spaces: humans against their mean neutral face, characters against their
    own, and the map from tracked faces' features to our renders'.
"""

from __future__ import annotations

import numpy as np

from emostudy.vocabulary import HUMAN
from stimuli_gen.characters.assets_io import character
from stimuli_gen.characters.landmarks import landmark_vertices
from stimuli_gen.humans.identities import HED_IDENTITIES
from stimuli_gen.methods.features import FeatureSpace
from stimuli_gen.methods.models import Models
from stimuli_gen.render.renderer import Camera
from stimuli_gen.training.databases import ExpressionDB
from stimuli_gen.training.steps.human_set import HEDImages
from stimuli_gen.training.steps.run import Run

__all__ = ["expression_classifier", "human_classifiers", "feature_spaces", "neutral_landmarks"]


def expression_classifier(
    run: Run,
    hs: HEDImages,
    ced: dict[str, ExpressionDB],
    c_img: dict[str, np.ndarray],
    c_test: np.ndarray,
) -> dict[str, np.ndarray]:
    """3a. Trained on HED, fine-tuned on CED-2D; returns its probabilities of every
    character image."""
    from stimuli_gen.training.classifier import export_onnx, train_classifier

    cfg = run.cfg
    fine = np.concatenate(
        [
            np.flatnonzero(~c_test)[: cfg.finetune_per_character] + k * cfg.ced_size
            for k in range(len(ced))
        ]
    )
    all_img = np.concatenate([c_img[c] for c in ced])
    all_lab = np.concatenate([ced[c].labels for c in ced])
    labels = hs.hed.labels
    net, hist = train_classifier(
        hs.images[~hs.test],
        labels[~hs.test],
        all_img[fine],
        all_lab[fine],
        seed=cfg.seed,
        epochs=cfg.classifier_epochs,
        progress=run.progress,
    )
    export_onnx(net, run.path("classifier"))
    run.write_config()
    models = Models(run.tmp)
    h_probs, _ = models.classifier(hs.images)  # for its metrics only
    c_probs = {c: models.classifier(c_img[c])[0] for c in ced}
    m = run.metrics["classifier"] = {
        "losses": hist,
        "human_test_accuracy": float(np.mean(h_probs[hs.test].argmax(1) == labels[hs.test])),
        "character_test_accuracy": {
            c: float(np.mean(c_probs[c][c_test].argmax(1) == ced[c].labels[c_test])) for c in ced
        },
    }
    run.log(
        f"classifier: human test accuracy {m['human_test_accuracy']:.3f}, characters "
        f"{m['character_test_accuracy']}"
    )
    return c_probs


def human_classifiers(
    run: Run, hs: HEDImages, c_probs: dict[str, np.ndarray], c_test: np.ndarray
) -> np.ndarray:
    """3b. The real-face network fine-tuned on HED twice; the rendered one's probabilities
    of every HED image (the HED is renders).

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
    real = np.stack(
        [face_input(img, classifier_points(p)) for img, p in zip(hs.images, hs.points, strict=True)]
    )
    _fine_tune_human(run, "human_classifier", real, hs, target, run.cfg.human_anchor)
    return _fine_tune_human(
        run, "rendered_human_classifier", hs.faces, hs, target, run.cfg.render_anchor
    )


def _fine_tune_human(
    run: Run, name: str, faces: np.ndarray, hs: HEDImages, target: float, anchor: float
) -> np.ndarray:
    """One human-face classifier (``run.files[name]``) fine-tuned on HED's training faces
    ``faces``, its temperature and metrics; its probabilities of every HED face."""
    from stimuli_gen.methods.networks import ExpressionClassifier
    from stimuli_gen.training.realface import (
        BASE_MODEL,
        export_onnx,
        finetune,
        sharpness_temperature,
    )

    cfg, test, labels = run.cfg, hs.test, hs.hed.labels
    net, losses = finetune(
        faces[~test],
        labels[~test],
        seed=cfg.seed,
        epochs=cfg.human_epochs,
        anchor=anchor,
        progress=run.progress,
    )
    path = run.path(name)
    export_onnx(net, path)
    temperature = sharpness_temperature(ExpressionClassifier(path)(faces[~test])[0], target)
    export_onnx(net, path, temperature)
    run.write_config()
    base_probs, _ = ExpressionClassifier(BASE_MODEL)(faces[test])
    h_probs, _ = ExpressionClassifier(path)(faces)
    m = run.metrics[name] = {
        "losses": losses,
        "anchor": anchor,
        "temperature": temperature,
        "mean_top_probability": float(h_probs[~test].max(1).mean()),
        "character_mean_top_probability": target,
        "hed_test_accuracy": float(np.mean(h_probs[test].argmax(1) == labels[test])),
        "hed_test_accuracy_before_finetune": float(np.mean(base_probs.argmax(1) == labels[test])),
    }
    run.log(
        f"{name.replace('_', ' ')}: HED test accuracy {m['hed_test_accuracy']:.3f} "
        f"(before fine-tuning {m['hed_test_accuracy_before_finetune']:.3f})"
    )
    return h_probs


def neutral_landmarks(cid: str) -> np.ndarray:
    """The 68 points of character ``cid`` at rest, in the 512² study frame."""
    ch = character(cid)
    return Camera(512).project(ch.pose({})[landmark_vertices(ch.mesh)])


def feature_spaces(
    run: Run, hs: HEDImages, ced: dict[str, ExpressionDB]
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """3c. The geometric feature spaces (into config.json); the features of every HED
    sample and of every character sample."""
    pts = hs.points
    spaces = {HUMAN: FeatureSpace.fit(pts, pts[hs.hed.labels == 0])}
    for c in ced:
        spaces[c] = FeatureSpace.fit(ced[c].points, neutral_landmarks(c)[None])
    run.config["features"] = {k: v.to_dict() for k, v in spaces.items()}
    run.config["features"]["human_tracked_map"] = _tracked_map(run, hs, spaces[HUMAN]).tolist()
    run.write_config()
    return spaces[HUMAN](pts), {c: spaces[c](ced[c].points) for c in ced}


def _tracked_map(run: Run, hs: HEDImages, space: FeatureSpace) -> np.ndarray:
    """The map from tracked faces' features to our renders' (``TrackedFeatures``): HED
    images rendered again at 384², tracked, and their features compared with their
    landmark vertices'. Fitted on training identities, measured on the held-out ones."""
    from stimuli_gen.frontend.registration import study_points
    from stimuli_gen.frontend.tracked_renders import tracked_set
    from stimuli_gen.frontend.tracker import to68
    from stimuli_gen.methods.features import fit_tracked_map

    cfg, hed = run.cfg, hs.hed
    test = np.isin(hed.identity, HED_IDENTITIES[-2:])
    rows = np.r_[
        np.flatnonzero(~test)[: cfg.tracked_map_samples],
        np.flatnonzero(test)[: cfg.tracked_map_samples // 5],
    ]
    points = tracked_set(
        hed.identity[rows],
        hed.weights[rows],
        hed.head[rows],
        workers=cfg.workers,
        progress=run.progress,
        desc="track human set",
    )
    marks = np.stack([to68(p) for p in points])
    ok = ~np.isnan(marks).any(axis=(1, 2))
    rows, marks = rows[ok], marks[ok]
    tracked = space(np.stack([study_points(m) for m in marks]))
    rendered = space(hs.points[rows])
    held = test[rows]
    m = fit_tracked_map(tracked[~held], rendered[~held])
    mapped = tracked @ m[:-1] + m[-1]
    run.metrics["tracked_features"] = {
        "images": int(len(rows)),
        "held_out": int(held.sum()),
        "rms_error_before_map": float(np.sqrt(np.mean((tracked[held] - rendered[held]) ** 2))),
        "rms_error_after_map": float(np.sqrt(np.mean((mapped[held] - rendered[held]) ** 2))),
    }
    run.log(f"tracked features: {run.metrics['tracked_features']}")
    return m
