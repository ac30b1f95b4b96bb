"""``emostudy stimuli metrics``: objective checks of a built stimulus set.

- Retarget error per secondary: the adaptation networks' held-out error (models'
  metrics.json), beside the paper's.
- Temporal jitter per method: the mean absolute second difference of the characters' 68
  landmarks (pixels at 512², per frame) over each clip, from the controller tracks the
  solutions give for the same takes.
- Recognition by an observer model: the observer classifier (another seed, other samples,
  characters only; no part in making the stimuli) names the emotion of every still and
  clip, by the same rule as the perceiving bots (``perception.observe``: a clip by its
  most expressive quarter of frames).
  Accuracy and confusion matrices per method and media.

This is a stand-in for human recognition, not a replacement: it says whether an intended
emotion is visible to a classifier of character faces.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from emostudy.manifest import load_manifest
from emostudy.vocabulary import EMOTIONS, HUMAN
from stimuli_gen.build.inputs import read_take

__all__ = ["stimulus_metrics", "write_metrics_markdown", "PAPER_ADAPTATION_L2"]

# The paper's per-controller L2 test errors of its three secondaries (section 3.4).
PAPER_ADAPTATION_L2 = (0.033, 0.091, 0.025)


def _confusion(true: list[str], pred: list[str]) -> np.ndarray:
    m = np.zeros((len(EMOTIONS), len(EMOTIONS)), dtype=int)
    for t, p in zip(true, pred, strict=True):
        m[EMOTIONS.index(t), EMOTIONS.index(p)] += 1
    return m


def stimulus_metrics(
    stimuli: str | Path, performances: str | Path, models: str | Path, protocol=None
) -> dict:
    """Every number of docs/stimuli-metrics.md, from a built folder and its inputs (the
    ``protocol``'s practice stimuli left out)."""
    from stimuli_gen.build.inputs import find_recordings
    from stimuli_gen.build.perception import observe, stimulus_frames
    from stimuli_gen.characters.assets_io import character
    from stimuli_gen.characters.landmarks import landmark_vertices
    from stimuli_gen.methods.base import available_methods, make_method
    from stimuli_gen.methods.models import Models
    from stimuli_gen.methods.networks import ExpressionClassifier
    from stimuli_gen.render.renderer import Camera

    stimuli, models_dir = Path(stimuli), Path(models)
    manifest = load_manifest(stimuli, verify=True)
    loaded = Models(models_dir)
    train_metrics = json.loads((models_dir / "metrics.json").read_text(encoding="utf-8"))
    observer = ExpressionClassifier(models_dir / loaded.config["files"]["observer"])
    practice = set()
    if protocol is not None:
        practice = {
            protocol.practice_trial(c).stimulus_id
            for c in protocol.levels(protocol.stimulus_kind_by)
        }
    entries = [e for e in manifest.stimuli if e.id not in practice]
    takes: set[tuple[str, str]] = {(e.actor, e.emotion) for e in entries}
    recordings = find_recordings(Path(performances), takes)
    characters = sorted({e.character for e in entries} - {HUMAN})
    methods = [m for m in available_methods() if any(e.method == m for e in entries)]
    solvers = {m: make_method(m, loaded, characters) for m in methods}
    camera = Camera(512)
    cache = {c: character(c) for c in characters}
    lms = {c: landmark_vertices(cache[c].mesh) for c in characters}
    jitter: dict[str, list[float]] = {m: [] for m in solvers}
    for key in sorted({(e.actor, e.emotion, e.character) for e in entries if e.character != HUMAN}):
        take = read_take(recordings[key[:2]])
        for m, solver in solvers.items():
            c = solver.run(take)[key[2]]
            pts = np.stack([camera.project(cache[key[2]].pose(row)[lms[key[2]]]) for row in c])
            jitter[m].append(float(np.mean(np.linalg.norm(np.diff(pts, n=2, axis=0), axis=-1))))
    recog: dict[tuple[str, str], dict[str, list[str]]] = {}
    for e in entries:
        probs = observe(observer, stimulus_frames(stimuli / e.path, e.kind))
        slot = recog.setdefault((e.method, e.kind), {"true": [], "pred": []})
        slot["true"].append(e.emotion)
        slot["pred"].append(EMOTIONS[int(np.argmax(probs))])
    recognition = {}
    for (method, kind), v in sorted(recog.items()):
        conf = _confusion(v["true"], v["pred"])
        recognition[f"{method}/{kind}"] = {
            "n": len(v["true"]),
            "accuracy": float(np.trace(conf) / max(conf.sum(), 1)),
            "confusion": conf.tolist(),
        }
    return {
        "adaptation": train_metrics["adaptation"],
        "observer_test_accuracy": train_metrics["observer"]["test_accuracy"],
        "classifier": train_metrics["classifier"],
        "transfer": train_metrics["transfer"],
        "blendshape": train_metrics["blendshape"],
        "matching_human_primary": train_metrics["matching_human_primary"],
        "jitter_px": {m: float(np.mean(v)) for m, v in jitter.items()},
        "recognition": recognition,
        "stimuli": len(entries),
    }


def _stability_rows(bs: dict) -> list[list[str]]:
    """One row per input (the held-out actor's true weights, a capture-like version, the
    front end's reading) and variant (CCVD itself, autoregressive, frame by frame)."""
    rows = []
    for kind, label in (
        ("clean", "true weights"),
        ("capture_like", "capture-like"),
        ("front_end", "front end's reading"),
    ):
        for variant, jitter in bs[kind]["jitter_mean_abs_second_difference"].items():
            rms = bs[kind]["rmse_vs_ccvd"].get(variant)
            rows.append([label, variant, f"{jitter:.5f}", "—" if rms is None else f"{rms:.4f}"])
    return rows


def _table(header: list[str], rows: list[list]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def write_metrics_markdown(
    m: dict, path: str | Path, machine: str = "", sheet: str | Path | None = None
) -> Path:
    """docs/stimuli-metrics.md from ``stimulus_metrics``' numbers (and a contact sheet)."""
    import os

    from emostudy.atomic import atomic_write_text

    secondaries = list(m["adaptation"])
    parts = [
        "# Stimulus metrics",
        "",
        "Written by `emostudy stimuli metrics` from the built stimulus set and the models' "
        "own test metrics; regenerate it after `emostudy train` or `stimuli build`."
        + (f" Machine: {machine}." if machine else ""),
        "",
        *(
            ["![the stills of every method](" + os.path.relpath(sheet, Path(path).parent) + ")", ""]
            if sheet
            else []
        ),
        "## Retarget error of the multi-character adaptation networks",
        "",
        "Held-out pairs; errors in units of each controller's range.",
        "",
        _table(
            ["secondary", "L2 per controller (mean squared)", "RMS", "paper"],
            [
                [
                    c,
                    f"{m['adaptation'][c]['mse_per_controller']:.4f}",
                    f"{m['adaptation'][c]['rmse']:.4f}",
                    PAPER_ADAPTATION_L2[k] if k < 3 else "",
                ]
                for k, c in enumerate(secondaries)
            ],
        ),
        "",
        "The paper's three numbers belong to its own characters (Bonnie, Ray, Malcolm); ours "
        "are other rigs, so only the order of magnitude compares.",
        "",
        "## Two-step filter against one step (human → primary, held-out identities)",
        "",
        _table(
            ["matching", "emotion agreement", "mean JS", "mean geometric distance"],
            [
                [
                    r["method"],
                    f"{r['emotion_agreement']:.3f}",
                    f"{r['mean_js']:.4f}",
                    f"{r['mean_geometric_distance']:.3f}",
                ]
                for r in m["matching_human_primary"]
            ],
        ),
        "",
        "## 3D expression transfer network: eq. 2 against MSE (held-out identities)",
        "",
        _table(
            ["loss", "L2 per controller", "RMS", "nearest CED label = human label"],
            [
                [
                    k,
                    f"{v['mse_per_controller']:.4f}",
                    f"{v['rmse']:.4f}",
                    f"{v['nearest_ced_label_agreement']:.3f}",
                ]
                for k, v in m["transfer"].items()
            ],
        ),
        "",
        "## Temporal stability",
        "",
        "Blendshape network (held-out actor "
        f"{m['blendshape']['test_actor']}), mean absolute second difference of the "
        "primary's controllers per frame (range units):",
        "",
        _table(
            ["input", "variant", "jitter", "RMS error against CCVD"],
            _stability_rows(m["blendshape"]),
        ),
        "",
        "Per method over the built clips: mean absolute second difference of the 68 "
        "landmarks (pixels per frame at 512²):",
        "",
        _table(
            ["method", "landmark jitter (px)"], [[k, f"{v:.3f}"] for k, v in m["jitter_px"].items()]
        ),
        "",
        "## Recognition by the observer model",
        "",
        f"The observer classifier scores {m['observer_test_accuracy']:.3f} on its own "
        "held-out character renders. On the stimuli:",
        "",
        _table(
            ["method / media", "n", "accuracy"],
            [[k, v["n"], f"{v['accuracy']:.3f}"] for k, v in m["recognition"].items()],
        ),
        "",
        "Confusion matrices (rows: intended emotion; columns: observer's answer):",
        "",
    ]
    short = [e[:4] for e in EMOTIONS]
    for k, v in m["recognition"].items():
        parts += [
            f"**{k}**",
            "",
            _table(["", *short], [[short[i], *row] for i, row in enumerate(v["confusion"])]),
            "",
        ]
    return atomic_write_text(Path(path), "\n".join(parts) + "\n")
