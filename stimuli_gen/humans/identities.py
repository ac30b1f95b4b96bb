"""Human faces beyond the four authored actors, and the human expression set (HED).

The stimuli's actors are 01–04 (``assets/characters.yaml``). The networks are trained on
other people, as the paper's were (HED: four public data sets; HEVD: RAVDESS' 24 actors).
Any other two-digit actor id is a generated identity: proportions, skin, hair and eyes drawn
from a seed, odd ids male (the RAVDESS rule). Generated ids:

- ``HED_IDENTITIES`` (11–22): the human expression set, labelled stills.
- ``HEVD_ACTORS`` (05–10): the performances CBD and CCVD are made from.

A HED sample is an emotion's FACS prototype at a random intensity with per-action-unit
jitter, a frame of speech (a syllable of the takes' sentence), a random blink and a small
head pose; it is rendered small for the classifier, and its 68 landmarks are projected for
the geometric features.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from emostudy.seeds import rng_for
from emostudy.vocabulary import EMOTIONS
from stimuli_gen.characters.catalog import ACTOR_IDS, Actor, expressions
from stimuli_gen.characters.face import FaceParams, build_face
from stimuli_gen.humans.arkit import ARKIT_52
from stimuli_gen.humans.performance import SYLLABLES, add_syllable

__all__ = [
    "HED_IDENTITIES",
    "HEVD_ACTORS",
    "identity",
    "HumanSet",
    "hed_samples",
    "expression_weights",
]

HED_IDENTITIES = tuple(f"{k:02d}" for k in range(11, 23))
HEVD_ACTORS = tuple(f"{k:02d}" for k in range(5, 11))
_IDX = {n: i for i, n in enumerate(ARKIT_52)}
_SKIN = (
    (0.96, 0.80, 0.68),
    (0.86, 0.68, 0.54),
    (0.72, 0.52, 0.38),
    (0.55, 0.38, 0.28),
    (0.93, 0.76, 0.65),
    (0.80, 0.60, 0.46),
)
_HAIR = (
    (0.08, 0.07, 0.07),
    (0.30, 0.18, 0.10),
    (0.45, 0.30, 0.16),
    (0.60, 0.45, 0.25),
    (0.20, 0.15, 0.12),
)


def _rgb(values: np.ndarray) -> tuple[float, float, float]:
    r, g, b = (float(v) for v in values)
    return r, g, b


def generated_params(aid: str) -> tuple[str, FaceParams]:
    """(sex, face) of a generated identity: human proportions (small eyes, long face)."""
    r = rng_for("identity", aid)
    male = int(aid) % 2 == 1
    skin = _SKIN[int(r.integers(len(_SKIN)))]
    return ("male" if male else "female"), FaceParams(
        head=(
            float(r.uniform(0.92, 1.02)),
            float(r.uniform(1.14, 1.22)),
            float(r.uniform(0.9, 0.97)),
        ),
        jaw_width=float(r.uniform(0.9, 0.98) if male else r.uniform(0.82, 0.9)),
        skin=skin,
        hair=_HAIR[int(r.integers(len(_HAIR)))],
        iris=_rgb(r.uniform(0.1, 0.5, 3)),
        lips=_rgb(np.clip(np.array(skin) * [0.85, 0.55, 0.6], 0, 1)),
        eye_radius=float(r.uniform(0.14, 0.16)),
        eye_spacing=float(r.uniform(0.31, 0.35)),
        brow_thickness=float(r.uniform(0.055, 0.065) if male else r.uniform(0.045, 0.055)),
        nose=(
            float(r.uniform(0.1, 0.15)),
            float(r.uniform(0.15, 0.19)),
            float(r.uniform(0.13, 0.17)),
        ),
        mouth_width=float(r.uniform(0.26, 0.32)),
        hair_style=("short" if male else ("bob", "bun")[int(r.integers(2))]),
    )


@cache
def identity(aid: str) -> Actor:
    """Actor ``aid``: an authored one (01–04, from the built assets) or a generated one."""
    if aid in ACTOR_IDS:
        from stimuli_gen.characters.assets_io import actor

        return actor(aid)
    sex, params = generated_params(aid)
    return Actor(aid, sex, params, build_face(params))


def expression_weights(emotion: str, intensity: float, rng: np.random.Generator) -> np.ndarray:
    """52 ARKit weights: the emotion's prototype with per-AU gains, speech, a blink."""
    ex = expressions()
    w = np.zeros(len(ARKIT_52))
    for au, strength in (ex["prototypes"][emotion] or {}).items():
        gain = rng.uniform(0.75, 1.2)
        for name, v in ex["action_units"][au].items():
            w[_IDX[name]] += intensity * strength * v * gain
    if rng.random() < 0.6:
        # One frame of the takes' speech: a syllable at a random phase (in syllables from
        # its centre), with the lips meeting between syllables. A still with a jaw alone
        # taught the classifier that a spoken "i" (lips spread) is a smile.
        vowel, stressed = SYLLABLES[rng.integers(len(SYLLABLES))]
        x = rng.uniform(-0.5, 0.5)
        closing = np.exp(-0.5 * ((abs(x) - 0.5) / 0.15) ** 2)
        add_syllable(w, vowel, stressed, np.exp(-0.5 * (x / 0.32) ** 2), closing)
    blink = rng.uniform(0, 1) ** 4
    w[_IDX["eyeBlinkLeft"]] += blink
    w[_IDX["eyeBlinkRight"]] += blink
    w += np.abs(rng.normal(0, 0.03, len(w))) * (rng.random(len(w)) < 0.15)
    return np.clip(w, 0.0, 1.0)


@dataclass
class HumanSet:
    """Labelled human expressions (the HED): what the classifier first learns from."""

    identity: np.ndarray  # N, actor ids
    labels: np.ndarray  # N, index into EMOTIONS
    intensity: np.ndarray  # N
    weights: np.ndarray  # N × 52
    head: np.ndarray  # N × 3 (yaw, pitch, roll) radians

    def __len__(self) -> int:
        return len(self.labels)


def hed_samples(
    n_per_class: int = 1000, identities: tuple[str, ...] = HED_IDENTITIES, seed: int = 0
) -> HumanSet:
    """The HED's expressions (balanced over the seven emotions and the identities)."""
    rng = rng_for("hed", seed)
    n = n_per_class * len(EMOTIONS)
    labels = np.arange(n) % len(EMOTIONS)
    rng.shuffle(labels)
    ids = np.array([identities[k % len(identities)] for k in range(n)])
    rng.shuffle(ids)
    intensity = np.where(labels == 0, 0.0, rng.uniform(0.35, 1.0, n))
    weights = np.stack(
        [
            expression_weights(EMOTIONS[lab], s, rng)
            for lab, s in zip(labels, intensity, strict=True)
        ]
    )
    head = rng.uniform(-1, 1, (n, 3)) * [0.06, 0.04, 0.03]
    return HumanSet(ids, labels, intensity, weights, head)
