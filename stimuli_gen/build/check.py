"""``emostudy stimuli check``: do the stimuli show what they should? Run it before recruiting.

Every stimulus of a built folder is read by a classifier that had no part in making it:

- characters by the character observer (``models/observer.onnx``, as the perceiving bots;
  an imported character by its own, ``LIBRARY/<id>/models/observer.onnx``);
- human stimuli by the human-face classifier (``models/human_classifier.onnx``: trained on
  real faces, fine-tuned on our generated ones; the one Interpolation reads human faces
  with), on the face the tracker finds, framed as real faces are (``snapshots.face_input``).

A clip is read by the rule of the bots (``perception.observe``: its most expressive quarter
of frames). The result, per stimulus: the intended emotion, the seven probabilities and the
top answer; per method × media: how many read as intended and how many as neutral, with
confusion matrices. ``--json`` writes the contract of docs/contracts.md.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from emostudy.errors import InputError
from emostudy.manifest import load_manifest
from emostudy.progress import Progress
from emostudy.vocabulary import EMOTIONS, HUMAN

__all__ = ["check_stimuli", "summary_rows", "confusion", "write_check_json", "CHECK_SCHEMA"]

CHECK_SCHEMA = "emostudy.stimuli-check/1"


class NoFaceError(InputError):
    """A human stimulus in which the tracker finds no face."""


def _faces(frames: np.ndarray, path: str) -> np.ndarray:
    """The human-face classifier's inputs of the frames where the tracker finds a face."""
    from emostudy.cache import per_process
    from stimuli_gen.frontend.tracker import FaceTracker, eye_centres, to68
    from stimuli_gen.render.snapshots import face_input

    tracker = per_process("face-tracker", FaceTracker)
    out, face = [], None
    for frame in frames:
        face = tracker.step(frame, face)
        if face is not None:
            out.append(face_input(frame, to68(face.points), eye_centres(face.points)))
    if not out:
        raise NoFaceError(f"{path}: the tracker finds no face in this human stimulus")
    return np.stack(out)


def _read(job: tuple) -> list[float]:
    """Worker: one stimulus → its seven probabilities."""
    from emostudy.cache import per_process
    from stimuli_gen.build.perception import observe, observe_inputs, stimulus_frames
    from stimuli_gen.methods.models import Models
    from stimuli_gen.methods.networks import ExpressionClassifier

    path, kind, character, models_dir = job
    models = per_process(("models", models_dir), lambda: Models(models_dir))
    frames = stimulus_frames(path, kind)
    if character == HUMAN:
        return [float(p) for p in observe_inputs(models.human_classifier, _faces(frames, path))]
    observer = _observer_file(models, character)
    clf = per_process(("observer", str(observer)), lambda: ExpressionClassifier(observer))
    return [float(p) for p in observe(clf, frames)]


def _observer_file(models, character: str) -> Path:
    """The observer of a character: an imported one's own (``train --character`` fine-tunes
    it on the character), else the models'."""
    from stimuli_gen.characters.library import character_models

    own = character_models(character)
    if own is not None:
        config = json.loads((own / "config.json").read_text(encoding="utf-8"))
        return own / config["files"]["observer"]
    return models.folder / models.config["files"]["observer"]


def check_stimuli(
    stimuli: str | Path,
    models: str | Path | None = None,
    workers: int | None = None,
    progress: Progress | None = None,
) -> dict:
    """Read every stimulus of a built folder (see the module docstring); returns the JSON
    contract as a dict."""
    from emostudy.parallel import run_jobs
    from stimuli_gen.methods.models import MODELS_DIR

    stimuli = Path(stimuli)
    manifest = load_manifest(stimuli, verify=True)
    models_dir = str(Path(models or MODELS_DIR))
    jobs = [(str(stimuli / e.path), e.kind, e.character, models_dir) for e in manifest.stimuli]
    probs = run_jobs(_read, jobs, workers, progress, "stimuli read")
    rows = []
    for e, p in zip(manifest.stimuli, probs, strict=True):
        rows.append(
            {
                "stimulus_id": e.id,
                "method": e.method,
                "character": e.character,
                "kind": e.kind,
                "emotion": e.emotion,
                "answer": EMOTIONS[int(np.argmax(p))],
                "probabilities": dict(zip(EMOTIONS, p, strict=True)),
            }
        )
    return {"schema": CHECK_SCHEMA, "stimuli": rows, "summary": summary_rows(rows)}


def summary_rows(rows: list[dict]) -> list[dict]:
    """Per method × kind (``human`` for the human stimuli): n, read as intended, read as
    neutral."""
    out: dict[tuple[str, str], dict[str, Any]] = {}
    for r in rows:
        s = out.setdefault(
            (r["method"], r["kind"]),
            {"method": r["method"], "kind": r["kind"], "n": 0, "correct": 0, "neutral": 0},
        )
        s["n"] += 1
        s["correct"] += r["answer"] == r["emotion"]
        s["neutral"] += r["answer"] == "neutral"
    return [out[k] for k in sorted(out)]


def confusion(rows: list[dict], method: str, kind: str) -> np.ndarray:
    """Intended emotion (rows) × top answer (columns), counts, in EMOTIONS order."""
    m = np.zeros((len(EMOTIONS), len(EMOTIONS)), dtype=int)
    for r in rows:
        if r["method"] == method and r["kind"] == kind:
            m[EMOTIONS.index(r["emotion"]), EMOTIONS.index(r["answer"])] += 1
    return m


def write_check_json(result: dict, path: str | Path) -> Path:
    from emostudy.atomic import atomic_write_text

    return atomic_write_text(path, json.dumps(result, indent=1) + "\n")


def report_text(result: dict) -> str:
    """What the command prints: recognition per method × media and per character × method,
    the confusion matrices and the stimuli that do not read as intended."""
    lines = ["method          kind   n   as intended   as neutral"]
    for s in result["summary"]:
        lines.append(
            f"{s['method']:15} {s['kind']:5} {s['n']:3}   "
            f"{s['correct']:3} ({s['correct'] / s['n']:4.0%})     {s['neutral']:3}"
        )
    by: dict[tuple[str, str], list[int]] = {}
    for r in result["stimuli"]:
        if r["character"] != HUMAN:
            n = by.setdefault((r["character"], r["method"]), [0, 0])
            n[0] += 1
            n[1] += r["answer"] == r["emotion"]
    lines += ["", "character       method          n   as intended"]
    lines += [
        f"{c:15} {m:15} {n:3}   {k:3} ({k / n:4.0%})" for (c, m), (n, k) in sorted(by.items())
    ]
    short = [e[:4] for e in EMOTIONS]
    for s in result["summary"]:
        m = confusion(result["stimuli"], s["method"], s["kind"])
        lines += [
            "",
            f"{s['method']} / {s['kind']} (rows: intended; columns: read as)",
            "      " + " ".join(f"{c:>4}" for c in short),
        ]
        lines += [
            f"{short[i]:>5} " + " ".join(f"{v:4d}" for v in row)
            for i, row in enumerate(m)
            if row.sum()
        ]
    wrong = [r for r in result["stimuli"] if r["answer"] != r["emotion"]]
    lines += ["", f"{len(wrong)} of {len(result['stimuli'])} stimuli do not read as intended:"]
    lines += [
        f"  {r['stimulus_id']}: read as {r['answer']} "
        f"(p = {r['probabilities'][r['answer']]:.2f}; "
        f"{r['emotion']} {r['probabilities'][r['emotion']]:.2f})"
        for r in wrong
    ]
    return "\n".join(lines)
