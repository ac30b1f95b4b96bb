"""Step 5. Primary → secondary pairs by the two-step filter, and one adaptation MLP per
secondary (paper 3.4); ``train --character`` makes an imported character's the same way."""

from __future__ import annotations

import numpy as np

from stimuli_gen.characters.assets_io import character
from stimuli_gen.training.databases import ExpressionDB
from stimuli_gen.training.matching import two_step_match
from stimuli_gen.training.mlp import MLP
from stimuli_gen.training.steps.run import (
    PRIMARY,
    SECONDARIES,
    FitJob,
    Run,
    controls_error,
)
from stimuli_gen.training.steps.transfer import match_quality

__all__ = ["adaptation", "adaptation_job", "adaptation_metrics"]


def adaptation_job(
    primary: ExpressionDB,
    p_probs: np.ndarray,
    p_z: np.ndarray,
    target: ExpressionDB,
    t_probs: np.ndarray,
    t_z: np.ndarray,
    test: np.ndarray,
    top_k: int,
    hidden: tuple[int, ...],
    epochs: int,
    seed: int,
) -> tuple[FitJob, np.ndarray]:
    """The network primary → ``target`` to fit, on the primary's training rows paired with
    the target's samples by the two-step filter; and those pairs (one per primary row)."""
    pairs = two_step_match(p_probs, p_z, t_probs, t_z, top_k)
    n_out = len(character(target.character).rig.names)
    job = FitJob(
        (primary.controls.shape[1], *hidden, n_out),
        seed,
        primary.controls[~test],
        target.controls[pairs][~test],
        epochs,
        0.01,
    )
    return job, pairs


def adaptation_metrics(
    net: MLP,
    primary: ExpressionDB,
    p_probs: np.ndarray,
    p_z: np.ndarray,
    target: ExpressionDB,
    t_probs: np.ndarray,
    t_z: np.ndarray,
    pairs: np.ndarray,
    test: np.ndarray,
    top_k: int,
) -> tuple[dict, dict]:
    """On the held-out primary rows: how well the pairs agree, and the network's error."""
    quality = match_quality(
        p_probs[test],
        p_z[test],
        primary.labels[test],
        t_probs,
        t_z,
        target.labels,
        pairs[test],
        f"two-step (top {top_k} by JS, then L2)",
    )
    rig = character(target.character).rig
    pred = np.clip(net.predict(primary.controls[test]), rig.lower, rig.upper)
    return quality, controls_error(pred, target.controls[pairs][test], rig.lower, rig.upper)


def adaptation(
    run: Run,
    ced: dict[str, ExpressionDB],
    c_probs: dict[str, np.ndarray],
    c_z: dict[str, np.ndarray],
    c_test: np.ndarray,
) -> None:
    """Every secondary's network, trained in parallel; files and metrics into ``run``."""
    cfg, p = run.cfg, ced[PRIMARY]
    made = [
        adaptation_job(
            p,
            c_probs[PRIMARY],
            c_z[PRIMARY],
            ced[c],
            c_probs[c],
            c_z[c],
            c_test,
            cfg.top_k,
            cfg.adapt_hidden,
            cfg.adapt_epochs,
            cfg.seed,
        )
        for c in SECONDARIES
    ]
    matching, errors = {}, {}
    for c, net, (_, pairs) in zip(SECONDARIES, run.fit([j for j, _ in made]), made, strict=True):
        net.to_onnx(run.path(f"adapt_{c}"), f"adapt_{c}")
        matching[c], errors[c] = adaptation_metrics(
            net,
            p,
            c_probs[PRIMARY],
            c_z[PRIMARY],
            ced[c],
            c_probs[c],
            c_z[c],
            pairs,
            c_test,
            cfg.top_k,
        )
    run.metrics["matching_primary_secondary"] = matching
    run.metrics["adaptation"] = errors
    run.log(f"adaptation test errors: {errors}")
