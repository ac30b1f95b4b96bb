"""Step 6b. The blendshape adaptation network (solution 2, paper section 4) with its rollout
graph, and the frame-by-frame variant of the paper's ablation; trained on every HEVD actor
but the last, tested on it.

Both learn from each take's true weights and the front end's reading of its render, each
also in ``capture_copies`` capture-like versions (the same CCVD targets: the same
performance, another person and device), and from the versions of 6a, each with its own
CCVD and one capture-like version. The autoregressive network is first trained with
teacher forcing (noise on the fed-back history), then for ``rollout_rounds`` rounds on its
own rollouts (DAgger): each round runs it on every training take, adds the inputs it really
sees ([w_t, its own last outputs]) with CCVD_t as their target, and goes on training, so
that it learns to come back from its own errors. Its loss also weighs the second difference
of what it rolls out (``smoothness``; :func:`smooth_targets`). Last,
``rollout_bptt_epochs`` epochs train it through its whole rollouts
(:meth:`MLP.fit_rollout`).
"""

from __future__ import annotations

import numpy as np

from stimuli_gen.characters.assets_io import character
from stimuli_gen.methods.models import Models
from stimuli_gen.training.mlp import MLP
from stimuli_gen.training.mlp_onnx import rollout_graph
from stimuli_gen.training.steps.blendshape_data import BlendshapeData, capture_like
from stimuli_gen.training.steps.run import PRIMARY, FitJob, Run, controls_error

__all__ = ["blendshape_networks", "history_rows", "smooth_targets", "rollout", "jitter"]


def history_rows(
    weights: np.ndarray, controls: np.ndarray, neutral: np.ndarray, history: int
) -> np.ndarray:
    """Inputs [w_t, c_{t-1}, …, c_{t-history}] of one take (neutral before the start)."""
    pad = np.vstack([np.tile(neutral, (history, 1)), controls])
    past = [pad[history - k : len(pad) - k] for k in range(1, history + 1)]
    return np.hstack([weights, *past])


def smooth_targets(x: np.ndarray, y: np.ndarray, n_weights: int, smoothness: float) -> np.ndarray:
    """Targets for rows ``x`` = [weights…, c_{t-1}, c_{t-2}, …] that add the output's second
    difference to the square loss: ‖ŷ − y‖² + λ‖ŷ − (2c_{t-1} − c_{t-2})‖² is, up to a
    constant and a factor, ‖ŷ − (y + λ(2c_{t-1} − c_{t-2})) / (1 + λ)‖². With the rollout's
    own outputs as c, that is the jitter of the sequence it rolls out."""
    if not smoothness:
        return y
    m = y.shape[1]
    if x.shape[1] < n_weights + 2 * m:
        raise ValueError("smoothness needs a history of at least two frames")
    c1, c2 = x[:, n_weights : n_weights + m], x[:, n_weights + m : n_weights + 2 * m]
    return (y + smoothness * (2 * c1 - c2)) / (1 + smoothness)


def jitter(controls: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """Mean absolute second difference per frame, in units of each controller's range."""
    c = controls / np.maximum(upper - lower, 1e-9)
    return float(np.mean(np.abs(np.diff(c, n=2, axis=0))))


def rollout(
    net: MLP,
    weights: np.ndarray,
    history: int,
    neutral: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
) -> np.ndarray:
    """The network run on its own outputs, as ``blendshape_rollout.onnx`` runs it, for K
    takes of one length at once: K × T × 52 weights → K × T × M controllers."""
    k, t = weights.shape[:2]
    past = [np.tile(neutral, (k, 1))] * history
    out = np.empty((k, t, len(neutral)))
    for i in range(t):
        y = np.clip(net.predict(np.hstack([weights[:, i], *past])), lower, upper)
        out[:, i] = y
        past = [y, *past[:-1]]
    return out


def _by_length(seqs: list[np.ndarray]) -> list[np.ndarray]:
    """The indices of ``seqs`` in groups of one length, in order of first appearance:
    rollouts run a group at once."""
    groups: dict[int, list[int]] = {}
    for k, x in enumerate(seqs):
        groups.setdefault(len(x), []).append(k)
    return [np.array(g) for g in groups.values()]


def _training_pairs(
    run: Run, data: BlendshapeData
) -> tuple[list[np.ndarray], list[np.ndarray], dict[int, list[np.ndarray]]]:
    """Every training take's input versions with its CCVD as the target; and the
    capture-like versions of every take (the test actor's are measured on)."""
    cfg, n = run.cfg, data.performed
    cbd, names = data.cbd, data.names
    performed, extra = list(range(n)), list(range(n, len(cbd)))
    versions = dict(
        zip(
            performed,
            capture_like(
                [cbd[k] for k in performed],
                [names[k] for k in performed],
                cfg.capture_copies,
                cfg.seed,
            ),
            strict=True,
        )
    )
    versions.update(
        zip(
            extra,
            capture_like([cbd[k] for k in extra], [names[k] for k in extra], 1, cfg.seed),
            strict=True,
        )
    )
    read_versions = dict(
        zip(
            performed,
            capture_like(
                data.read, [f"{names[k]}-read" for k in performed], cfg.capture_copies, cfg.seed
            ),
            strict=True,
        )
    )

    def take_versions(k: int) -> list[np.ndarray]:
        seen = [data.read[k], *read_versions[k]] if k < n else []
        return [cbd[k], *versions[k], *seen]

    test_actor = cfg.hevd_actors[-1]
    train_rows = [k for k, a in enumerate(data.actors) if a != test_actor]
    inputs = [w for k in train_rows for w in take_versions(k)]
    targets = [data.ccvd[k] for k in train_rows for _ in take_versions(k)]
    return inputs, targets, versions


def blendshape_networks(run: Run, data: BlendshapeData) -> None:
    """Both networks trained, exported and measured on the test actor."""
    cfg = run.cfg
    rig = character(PRIMARY).rig
    neutral, lo, hi = rig.vector({}), rig.lower, rig.upper
    inputs, targets, versions = _training_pairs(run, data)
    x_ar = np.vstack(
        [history_rows(w, c, neutral, cfg.history) for w, c in zip(inputs, targets, strict=True)]
    )
    x_fr, y_bs = np.vstack(inputs), np.vstack(targets)
    # Noise on the ARKit inputs is relative to each weight's spread (some barely move).
    noise = np.r_[
        x_fr.std(0) * cfg.weights_noise, np.tile((hi - lo) * cfg.history_noise, cfg.history)
    ]
    n_w = x_fr.shape[1]  # the ARKit inputs of a row
    y_ar = smooth_targets(x_ar, y_bs, n_w, cfg.smoothness)
    ar, fr = run.fit(
        [
            FitJob(
                (x_ar.shape[1], *cfg.blend_hidden, y_bs.shape[1]),
                cfg.seed,
                x_ar,
                y_ar,
                cfg.blend_epochs,
                cfg.blend_lr,
                x_noise=noise,
            ),
            FitJob(
                (52, *cfg.blend_hidden, y_bs.shape[1]),
                cfg.seed,
                x_fr,
                y_bs,
                cfg.blend_epochs,
                cfg.blend_lr,
            ),
        ]
    )
    x_seen, y_seen = [x_ar], [y_ar]
    groups = _by_length(inputs)
    w_groups = [np.stack([inputs[k] for k in g]) for g in groups]
    for r in range(1, cfg.rollout_rounds + 1):
        own: list[np.ndarray] = [np.empty(0)] * len(inputs)
        for g, w in zip(groups, w_groups, strict=True):
            for k, o in zip(g, rollout(ar, w, cfg.history, neutral, lo, hi), strict=True):
                own[k] = o
        x_seen.append(
            np.vstack(
                [history_rows(w, o, neutral, cfg.history) for w, o in zip(inputs, own, strict=True)]
            )
        )
        y_seen.append(smooth_targets(x_seen[-1], y_bs, n_w, cfg.smoothness))
        run.log(
            f"blendshape rollout round {r}: RMS against CCVD "
            f"{controls_error(np.vstack(own), y_bs, lo, hi)['rmse']:.4f}"
        )
        ar.fit(
            np.vstack(x_seen),
            np.vstack(y_seen),
            epochs=cfg.rollout_epochs,
            lr=cfg.blend_lr * cfg.rollout_lr_decay**r,
            x_noise=noise,
            resume=r,
        )
    if cfg.rollout_bptt_epochs:
        loss = ar.fit_rollout(
            w_groups,
            [np.stack([targets[k] for k in g]) for g in groups],
            cfg.history,
            neutral,
            lo,
            hi,
            cfg.rollout_bptt_epochs,
            cfg.rollout_bptt_lr,
            smoothness=cfg.smoothness,
            progress=run.progress,
        )
        run.log(f"blendshape through its rollouts: loss {loss[0]:.4f} -> {loss[-1]:.4f}")
    ar.to_onnx(run.path("blendshape"), "blendshape")
    rollout_graph(
        ar, run.path("blendshape_rollout"), cfg.history, lo, hi, neutral, "blendshape_rollout"
    )
    fr.to_onnx(run.path("blendshape_frame"), "blendshape_frame")
    run.config.update(history=cfg.history)
    run.write_config()
    run.metrics["blendshape"] = _measure(run, data, versions)
    run.log(f"blendshape: {run.metrics['blendshape']}")


def _measure(run: Run, data: BlendshapeData, versions: dict[int, list[np.ndarray]]) -> dict:
    """Jitter and RMS against CCVD of both networks on the test actor's takes: clean,
    capture-like and as the front end reads them."""
    from stimuli_gen.methods.blendshape import Blendshape

    cfg = run.cfg
    rig = character(PRIMARY).rig
    lo, hi = rig.lower, rig.upper
    models = Models(run.tmp)
    variants = {
        "autoregressive": Blendshape(models, history=True),
        "frame_by_frame": Blendshape(models, history=False),
    }
    test_actor = cfg.hevd_actors[-1]
    test = [k for k in range(data.performed) if data.actors[k] == test_actor]
    result: dict = {
        "test_actor": test_actor,
        "capture_copies": cfg.capture_copies,
        "region_versions": cfg.region_versions,
        "mix_versions": cfg.mix_versions,
        "free_versions": cfg.free_versions,
        "rollout_rounds": cfg.rollout_rounds,
        "rollout_bptt_epochs": cfg.rollout_bptt_epochs,
    }
    kinds = [
        ("clean", [(data.cbd[k], data.ccvd[k]) for k in test]),
        ("capture_like", [(versions[k][0], data.ccvd[k]) for k in test]),
        ("front_end", [(data.read[k], data.ccvd[k]) for k in test]),
    ]
    for kind, takes in kinds:
        jit = {"ccvd": float(np.mean([jitter(c, lo, hi) for _, c in takes]))}
        err = {}
        for name, method in variants.items():
            out = [(method.primary_controls(w), c) for w, c in takes]
            jit[name] = float(np.mean([jitter(o, lo, hi) for o, _ in out]))
            err[name] = float(np.mean([controls_error(o, c, lo, hi)["rmse"] for o, c in out]))
        result[kind] = {"jitter_mean_abs_second_difference": jit, "rmse_vs_ccvd": err}
    return result
