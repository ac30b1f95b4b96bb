"""Perceiving bots: simulated participants who answer from what they are shown.

A policy for ``study_app.bots`` (``emostudy bots --policy perceiving``). It decodes the
served stimulus bytes (PNG or MP4) and lets the *observer* classifier
(``models/observer.onnx``: another seed, other samples, characters only, not used to make
any stimulus) judge them. It is blind to the stimulus' method, character and intended
emotion: a bot sees what a participant's browser gets, never the manifest.

- Expression: the observer's probabilities (for a clip, the mean over the quarter of its
  frames that look least neutral, the way a viewer picks up the peak), sharpened or
  flattened by the participant's temperature, pulled towards "neutral" by their bias, and
  sampled; with the participant's lapse rate the answer is a random option (incl. "Other").
- Intensity: 1 + 6 × (1 − p(neutral)), plus the participant's scale offset and trial noise.
- Appeal: the observer cannot judge attractiveness. The stand-in is 4 + 2 × (how clearly the
  face reads: the top probability minus the second), plus offset and noise. Take it as a
  placeholder, not a model of appeal.
- Response time: log-normal, longer when the observer is unsure (entropy).

Each participant's traits (temperature, neutral bias, lapse rate, scale offsets) are drawn
from their bot seed, so the same seeds give the same study. The observer's reading of a
stimulus depends only on its bytes, so the bots of one run share it (:class:`Readings`, by
sha256): each stimulus is decoded and judged once, and every bot draws its own answer from
that reading with its own traits. A human is the real judge:
these bots show whether an intended emotion is visible to a classifier of character faces,
and let the pipeline be exercised with answers that depend on the stimuli.
"""

from __future__ import annotations

import hashlib
import io
import math
import random
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from emostudy.vocabulary import EMOTIONS

__all__ = [
    "observe",
    "observe_inputs",
    "stimulus_frames",
    "Readings",
    "PerceivingPolicy",
    "make_policy",
    "Traits",
]


@dataclass(frozen=True)
class Traits:
    temperature: float  # > 1 flattens the observer's probabilities (less decisive)
    neutral_bias: float  # probability mass moved to "neutral"
    lapse: float  # chance of a random answer
    intensity_offset: float
    appeal_offset: float

    @classmethod
    def draw(cls, rng: random.Random) -> Traits:
        return cls(
            rng.uniform(0.8, 1.6),
            rng.uniform(0.0, 0.25),
            rng.uniform(0.02, 0.08),
            rng.gauss(0.0, 0.6),
            rng.gauss(0.0, 0.8),
        )


def observe(observer, frames: np.ndarray) -> np.ndarray:
    """An observer's 7 probabilities for a stimulus's frames (one for a still): a clip is
    read by its most expressive quarter, the frames the observer finds least neutral (a
    clip starts and ends at rest). The one rule for the bots and ``stimuli metrics``."""
    from stimuli_gen.render.snapshots import classifier_input

    return observe_inputs(observer, classifier_input(frames))


def observe_inputs(classifier, inputs: np.ndarray) -> np.ndarray:
    """:func:`observe`'s rule on a classifier's prepared 64² inputs (K of them)."""
    probs, _ = classifier(inputs)
    if len(probs) > 1:
        k = max(1, len(probs) // 4)
        probs = probs[np.argsort(probs[:, 0], kind="stable")[:k]]
    return probs.mean(0)


def stimulus_frames(path, kind: str) -> np.ndarray:
    """Frames (K × H × W × 3 uint8; one for a still) of a stimulus file (a path; a still may
    also be an open binary file)."""
    if kind == "image":
        from PIL import Image

        return np.asarray(Image.open(path).convert("RGB"))[None]
    from stimuli_gen.render.video import read_frames

    return read_frames(Path(path))[0]


def _decode(stimulus: bytes, kind: str) -> np.ndarray:
    """Frames of a served PNG or MP4 (its bytes, as a bot receives them)."""
    if kind == "image":
        return stimulus_frames(io.BytesIO(stimulus), kind)
    with tempfile.NamedTemporaryFile(suffix=".mp4") as f:
        f.write(stimulus)
        f.flush()
        return stimulus_frames(f.name, kind)


class Readings:
    """The observer's 7 probabilities per stimulus, by the sha256 of its bytes, shared by
    the bots of one run (threads): each stimulus is decoded and judged once. It counts
    where the time goes (``summary``)."""

    def __init__(self, observer):
        self.observer = observer
        self._lock = threading.Lock()
        self._done: dict[str, np.ndarray] = {}
        self._pending: dict[str, threading.Event] = {}
        self.judged = self.reused = 0
        self.decode_s = self.judge_s = 0.0

    def __call__(self, stimulus: bytes, kind: str) -> np.ndarray:
        key = hashlib.sha256(stimulus).hexdigest()
        while True:
            with self._lock:
                if key in self._done:
                    self.reused += 1
                    return self._done[key]
                event = self._pending.get(key)
                if event is None:  # this thread judges it
                    event = self._pending[key] = threading.Event()
                    break
            event.wait()  # another bot is judging it
        try:
            t0 = time.perf_counter()
            frames = _decode(stimulus, kind)
            t1 = time.perf_counter()
            probs = observe(self.observer, frames)
            t2 = time.perf_counter()
            with self._lock:
                self._done[key] = probs
                self.judged += 1
                self.decode_s += t1 - t0
                self.judge_s += t2 - t1
            return probs
        finally:
            with self._lock:
                self._pending.pop(key, None)
            event.set()

    def summary(self) -> str:
        return (
            f"the observer judged {self.judged} distinct stimuli (decoding "
            f"{self.decode_s:.1f} s, classifier {self.judge_s:.1f} s); "
            f"{self.reused} answers reused those readings"
        )


class PerceivingPolicy:
    """Answers from the observer model's view of the stimulus (see the module docstring).

    The participants made by :meth:`participant` share this policy's :class:`Readings`.
    """

    def __init__(
        self,
        models: str | Path | None = None,
        traits: Traits | None = None,
        observer=None,
        readings: Readings | None = None,
    ):
        if observer is None and readings is None:
            from stimuli_gen.methods.models import MODELS_DIR, Models
            from stimuli_gen.methods.networks import ExpressionClassifier

            m = Models(models or MODELS_DIR)
            observer = ExpressionClassifier(m.folder / m.config["files"]["observer"])
        self.readings = readings or Readings(observer)
        self.observer = self.readings.observer
        self.traits = traits

    def participant(self, seed: int) -> PerceivingPolicy:
        """This policy for one participant, with traits drawn from their seed."""
        return PerceivingPolicy(traits=Traits.draw(random.Random(seed)), readings=self.readings)

    def perceive(self, stimulus: bytes, kind: str) -> np.ndarray:
        """The observer's 7 probabilities for a stimulus (judged once per run)."""
        return self.readings(stimulus, kind)

    def summary(self) -> str:
        """Where the policy's time went (printed after a run)."""
        return self.readings.summary()

    def answer(self, view, stimulus: bytes, rng: random.Random) -> dict[str, Any]:
        t = self.traits or Traits(1.0, 0.0, 0.0, 0.0, 0.0)
        p = np.clip(self.perceive(stimulus, view.kind).astype(np.float64), 1e-9, 1)
        q = np.exp(np.log(p) / t.temperature)
        q /= q.sum()
        q = (1 - t.neutral_bias) * q
        q[0] += t.neutral_bias
        out: dict[str, Any] = {}
        for qid, values in view.options.items():
            if set(EMOTIONS) <= set(values):  # the expression question
                if rng.random() < t.lapse:
                    out[qid] = rng.choice(values)
                else:
                    out[qid] = rng.choices(EMOTIONS, weights=q.tolist())[0]
        strength = 1.0 - p[0]
        top = np.sort(p)[::-1]
        clarity = float(top[0] - top[1])
        scales = [
            (qid, vals) for qid, vals in view.options.items() if not set(EMOTIONS) <= set(vals)
        ]
        for qid, values in scales:
            lo, hi = int(values[0]), int(values[-1])
            if "appeal" in qid or "attract" in qid:
                x = 4 + 2 * clarity + t.appeal_offset + rng.gauss(0, 0.8)
            else:
                x = lo + (hi - lo) * strength + t.intensity_offset + rng.gauss(0, 0.7)
            out[qid] = str(min(hi, max(lo, int(round(x)))))
        entropy = float(-(p * np.log(p)).sum() / math.log(len(p)))
        out["rt_ms"] = round(rng.lognormvariate(7.2 + 0.5 * entropy, 0.3), 1)
        return out


def make_policy(seed: int = 0) -> PerceivingPolicy:
    """The entry point ``emostudy bots --policy perceiving`` loads."""
    return PerceivingPolicy()
