"""Step 4. Human → primary pairs by the two-step filter (paper 3.3), and the 3D expression
transfer networks: eq. 2's loss, and MSE, which solution 1 uses (docs/methods.md)."""

from __future__ import annotations

import numpy as np

from stimuli_gen.characters.assets_io import character
from stimuli_gen.training.databases import ExpressionDB
from stimuli_gen.training.matching import combined_match, js_divergence, two_step_match
from stimuli_gen.training.steps.human_set import HEDImages
from stimuli_gen.training.steps.run import FitJob, Run, controls_error

__all__ = ["transfer", "match_quality", "match_table"]


def match_quality(
    q_probs: np.ndarray,
    q_feats: np.ndarray,
    q_labels: np.ndarray,
    c_probs: np.ndarray,
    c_feats: np.ndarray,
    c_labels: np.ndarray,
    idx: np.ndarray,
    name: str,
) -> dict:
    """How well queries paired with candidates ``idx`` agree: the emotion label, the
    Jensen–Shannon divergence of their probabilities, the geometric distance."""
    js = np.array([js_divergence(p, c_probs[i]) for p, i in zip(q_probs, idx, strict=True)])
    geo = np.linalg.norm(q_feats - c_feats[idx], axis=1)
    return {
        "method": name,
        "emotion_agreement": float(np.mean(q_labels == c_labels[idx])),
        "mean_js": float(js.mean()),
        "mean_geometric_distance": float(geo.mean()),
    }


def match_table(
    q_probs: np.ndarray,
    q_feats: np.ndarray,
    q_labels: np.ndarray,
    c_probs: np.ndarray,
    c_feats: np.ndarray,
    c_labels: np.ndarray,
    top_k: int,
    combined_weights: tuple[float, ...],
) -> list[dict]:
    """Two-step against one-step (combined distance) on held-out queries."""

    def row(name: str, idx: np.ndarray) -> dict:
        return match_quality(q_probs, q_feats, q_labels, c_probs, c_feats, c_labels, idx, name)

    rows = [
        row(
            f"two-step (top {top_k} by JS, then L2)",
            two_step_match(q_probs, q_feats, c_probs, c_feats, top_k),
        ),
        row("emotion only (JS)", two_step_match(q_probs, q_feats, c_probs, c_feats, 1)),
        row("geometry only (L2)", combined_match(q_probs, q_feats, c_probs, c_feats, weight=1e6)),
    ]
    for w in combined_weights:
        rows.append(
            row(
                f"one-step JS + {w:g}·L2",
                combined_match(q_probs, q_feats, c_probs, c_feats, weight=w),
            )
        )
    return rows


def transfer(
    run: Run,
    hs: HEDImages,
    h_probs: np.ndarray,
    h_z: np.ndarray,
    primary: ExpressionDB,
    c_probs: np.ndarray,
    c_z: np.ndarray,
) -> None:
    """Pairs, both networks (their files and test errors into ``run``)."""
    cfg, test, labels = run.cfg, hs.test, hs.hed.labels
    match = two_step_match(h_probs, h_z, c_probs, c_z, cfg.top_k)
    run.metrics["matching_human_primary"] = match_table(
        h_probs[test],
        h_z[test],
        labels[test],
        c_probs,
        c_z,
        primary.labels,
        cfg.top_k,
        cfg.combined_weights,
    )
    rig = character(primary.character).rig
    x_h = np.c_[h_probs, h_z]
    y_h = primary.controls[match]
    losses = ("eq2", "mse")
    jobs = [
        FitJob(
            (x_h.shape[1], *cfg.transfer_hidden, y_h.shape[1]),
            cfg.seed,
            x_h[~test],
            y_h[~test],
            cfg.transfer_epochs,
            0.01,
            loss=loss,
            y_range=(rig.lower, rig.upper),
        )
        for loss in losses
    ]
    result = {}
    for loss, net in zip(losses, run.fit(jobs), strict=True):
        net.to_onnx(run.path(f"transfer_{loss}"), f"transfer_{loss}")
        pred = np.clip(net.predict(x_h[test]), rig.lower, rig.upper)
        result[loss] = controls_error(pred, y_h[test], rig.lower, rig.upper)
        # Does the output keep the emotion? The classifier on its render is costly; the
        # nearest CED entry's label is a cheap proxy.
        near = np.argmin(((pred[:, None, :] - primary.controls[None, ::7, :]) ** 2).sum(-1), 1)
        result[loss]["nearest_ced_label_agreement"] = float(
            np.mean(primary.labels[::7][near] == labels[test])
        )
    run.metrics["transfer"] = result
    run.log(f"transfer network test errors: {result}")
