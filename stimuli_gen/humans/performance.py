"""Human performances: seeded ARKit-52 sequences, the stand-in for RAVDESS + face tracking.

For an actor, an emotion and an intensity, a 3.5 s sequence at 30 fps: the emotion's FACS
prototype (``assets/expressions.yaml``) with an onset–apex–offset envelope, the speech-like
mouth of RAVDESS' statement 2 ("Dogs are sitting by the door"), blinks, and small head
motion. Each actor has its own expressiveness (a fixed gain per action unit and its own
timing), drawn from the seed. Written as a RAVDESS folder (``write_ravdess``): each video
beside its Live Link Face CSV and its per-frame 68-point landmarks.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from emostudy.atomic import atomic_write_text
from emostudy.seeds import rng_for
from stimuli_gen.characters.catalog import expressions
from stimuli_gen.humans.arkit import ARKIT_52

__all__ = [
    "Performance",
    "generate",
    "add_syllable",
    "random_expression",
    "random_face",
    "INTENSITY",
    "SYLLABLES",
    "write_livelinkface",
]

FPS = 30.0
DURATION = 3.5
INTENSITY = {"normal": 0.6, "strong": 1.0}
# "Dogs are sit-ting by the door": (vowel viseme, stressed). o: rounded, a: open, i: spread.
SYLLABLES = (
    ("o", True),
    ("a", False),
    ("i", True),
    ("i", False),
    ("a", True),
    ("a", False),
    ("o", True),
)
_IDX = {n: i for i, n in enumerate(ARKIT_52)}


@dataclass(frozen=True)
class Performance:
    actor: str
    emotion: str
    intensity: str
    repetition: int
    weights: np.ndarray  # T × 52
    head: np.ndarray  # T × 3 (yaw, pitch, roll) radians
    apex_frame: int  # where the expression's envelope peaks (mid-clip if neutral)
    fps: float = FPS


def _smooth(t: np.ndarray, a: float, b: float) -> np.ndarray:
    x = np.clip((t - a) / max(b - a, 1e-9), 0, 1)
    return x * x * (3 - 2 * x)


def _prototype(emotion: str, gains: dict[str, float]) -> np.ndarray:
    ex = expressions()
    w = np.zeros(len(ARKIT_52))
    for au, strength in (ex["prototypes"][emotion] or {}).items():
        for name, v in ex["action_units"][au].items():
            w[_IDX[name]] += strength * v * gains.get(au, 1.0)
    return w


def random_expression(rng: np.random.Generator, most: int = 5) -> np.ndarray:
    """ARKit-52 weights of 1 to ``most`` action units of ``assets/expressions.yaml`` drawn
    at random, each at a strength U(0.3, 1): a face that is no emotion's prototype, for
    the teacher to name (the Blendshape network's "free" versions)."""
    units = expressions()["action_units"]
    names = sorted(units)
    w = np.zeros(len(ARKIT_52))
    for au in rng.choice(names, int(rng.integers(1, most + 1)), replace=False):
        strength = rng.uniform(0.3, 1.0)
        for name, v in units[au].items():
            w[_IDX[name]] += strength * v
    return w


def random_face(rng: np.random.Generator) -> np.ndarray:
    """ARKit-52 weights of one still face, as a photo shows a person: with probability 0.6
    an emotion's prototype at a strength U(0.15, 1), half of those with up to 2 other
    action units at up to half strength, else :func:`random_expression` at U(0.3, 1) of
    its strength; then gaze in one direction, partly closed lids and parted lips, each at
    a small random amount. The Blendshape network's "held faces": real faces are seldom
    our prototypes at our takes' strength, and a photo holds its face from the first frame.
    """
    emotions = [e for e in expressions()["prototypes"] if e != "neutral"]
    if rng.random() < 0.6:
        w = _prototype(str(rng.choice(emotions)), {}) * rng.uniform(0.15, 1.0)
        if rng.random() < 0.5:
            w += random_expression(rng, 2) * rng.uniform(0.0, 0.5)
    else:
        w = random_expression(rng) * rng.uniform(0.3, 1.0)
    look, gaze = rng.uniform(0.0, 0.3), str(rng.choice(["Up", "Down", "In", "Out"]))
    for side in ("Left", "Right"):
        w[_IDX[f"eyeLook{gaze}{side}"]] += look
        w[_IDX[f"eyeBlink{side}"]] += rng.uniform(0.0, 0.3)
    w[_IDX["jawOpen"]] += rng.uniform(0.0, 0.15)
    return np.clip(w, 0.0, 1.0)


def add_syllable(w: np.ndarray, vowel: str, stressed: bool, pulse, closing) -> None:
    """Add one spoken syllable to weights ``w`` (… × 52), in place: the jaw and the vowel's
    lip shape at ``pulse`` (0–1, per frame), the lips meeting at ``closing``. The HED's
    stills use it too, so that the classifiers see speech as the takes show it."""
    w[..., _IDX["jawOpen"]] += pulse * (0.32 if stressed else 0.2)
    if vowel == "o":
        w[..., _IDX["mouthFunnel"]] += 0.35 * pulse
        w[..., _IDX["mouthPucker"]] += 0.2 * pulse
    elif vowel == "i":
        w[..., _IDX["mouthStretchLeft"]] += 0.2 * pulse
        w[..., _IDX["mouthStretchRight"]] += 0.2 * pulse
    w[..., _IDX["mouthClose"]] += 0.1 * closing


def generate(
    actor: str,
    emotion: str,
    intensity: str = "normal",
    repetition: int = 1,
    seed: int = 0,
    apex: np.ndarray | None = None,
) -> Performance:
    """One seeded performance; the same arguments give the same numbers. ``apex`` (52
    weights at the apex, before the intensity) stands for the emotion's prototype: the
    take keeps its timing, speech, blinks and head motion."""
    person = rng_for("actor", seed, actor)  # the actor's style, fixed per actor
    gains = {au: float(person.uniform(0.8, 1.15)) for au in expressions()["action_units"]}
    onset, hold = person.uniform(0.35, 0.6), person.uniform(1.6, 2.1)
    take = rng_for("take", seed, actor, emotion, intensity, repetition)
    n = int(round(DURATION * FPS))
    t = np.arange(n) / FPS
    start = onset + take.uniform(-0.05, 0.1)
    apex_at = start + take.uniform(0.5, 0.8)
    release = apex_at + hold * take.uniform(0.9, 1.05)
    env = _smooth(t, start, apex_at) * (1 - _smooth(t, release, min(release + 0.6, DURATION)))
    face = _prototype(emotion, gains) if apex is None else np.asarray(apex, float)
    w = np.outer(env, face * INTENSITY[intensity])
    # Speech: one jaw pulse per syllable, with its vowel's lip shape.
    speech_start = take.uniform(0.8, 1.0)
    rate = person.uniform(4.0, 5.0)  # syllables per second
    for k, (vowel, stressed) in enumerate(SYLLABLES):
        centre = speech_start + (k + 0.5) / rate
        pulse = np.exp(-0.5 * ((t - centre) / (0.32 / rate)) ** 2)
        closing = np.exp(-0.5 * ((t - centre - 0.5 / rate) / (0.15 / rate)) ** 2)
        add_syllable(w, vowel, stressed, pulse, closing)
    # Blinks: about every 2.5–4 s, 150 ms each.
    blink_t = take.uniform(0.2, 1.2)
    while blink_t < DURATION:
        b = np.exp(-0.5 * ((t - blink_t) / 0.045) ** 2)
        w[:, _IDX["eyeBlinkLeft"]] += b
        w[:, _IDX["eyeBlinkRight"]] += b
        blink_t += take.uniform(2.5, 4.0)
    # Small head motion: a slow sway plus a nod on the stressed syllables.
    phase = take.uniform(0, 2 * np.pi, 3)
    head = np.c_[
        0.04 * np.sin(2 * np.pi * 0.3 * t + phase[0]),
        0.025 * np.sin(2 * np.pi * 0.45 * t + phase[1]),
        0.015 * np.sin(2 * np.pi * 0.2 * t + phase[2]),
    ]
    w = np.clip(w, 0.0, 1.0)
    apex_frame = int(np.argmax(env)) if emotion != "neutral" else n // 2
    return Performance(actor, emotion, intensity, repetition, w, head, apex_frame, FPS)


def _timecode(seconds: float, fps: float) -> str:
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    frames = (s - int(s)) * fps
    return f"{int(h):02d}:{int(m):02d}:{int(s):02d}:{frames:06.3f}"


def write_livelinkface(perf: Performance, path: str | Path, start_s: float = 3600.0) -> Path:
    """The performance as a Live Link Face CSV (PascalCase names, head rotations)."""
    pascal = [n[0].upper() + n[1:] for n in ARKIT_52]
    extra = [
        "HeadYaw",
        "HeadPitch",
        "HeadRoll",
        "LeftEyeYaw",
        "LeftEyePitch",
        "LeftEyeRoll",
        "RightEyeYaw",
        "RightEyePitch",
        "RightEyeRoll",
    ]
    lines = [",".join(["Timecode", "BlendShapeCount", *pascal, *extra])]
    for f in range(len(perf.weights)):
        vals = [f"{v:.10f}" for v in perf.weights[f]]
        head = [f"{v:.10f}" for v in perf.head[f]] + ["0.0000000000"] * 6
        lines.append(",".join([_timecode(start_s + f / perf.fps, perf.fps), "61", *vals, *head]))
    return atomic_write_text(path, "\n".join(lines) + "\n")
