"""Simulated raw trial data with known true effects, to exercise the analysis before (or
instead of) real sessions, and to power-plan a study.

The defaults are shaped like Pan et al. 2023 (section 5.5): the per-media mean recognition,
intensity and appeal of each method. Each trial's answer is drawn from a participant-level
model (random intercepts, emotion difficulty, a neutral bias in errors); the intercepts are
calibrated so the expected cell means equal the given targets.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import yaml
from scipy import optimize, special, stats

from analysis.paper import PAPER_MEANS
from emostudy.errors import InputError
from emostudy.protocol import RESPONSES, Protocol
from emostudy.userfiles import MAX_YAML_BYTES, check_yaml_aliases, read_user_text
from emostudy.vocabulary import HUMAN

__all__ = [
    "SimulationEffects",
    "PAPER_EFFECTS",
    "load_effects",
    "simulate_raw",
    "simulate_study",
    "SimulatedStudy",
]

# Paper 5.5: means over all characters per method, for video and image. The human stimuli's
# means are not reported; those here are our assumptions.
_HUMAN: dict[str, Any] = {
    "recognition": 0.60,
    "intensity": {"video": 4.6, "image": 4.4},
    "appeal": 4.3,
}
_PAPER: dict[str, dict[str, dict[str, float]]] = {
    media: {
        measure: {
            **by_method,
            HUMAN: (
                _HUMAN[measure][media] if isinstance(_HUMAN[measure], dict) else _HUMAN[measure]
            ),
        }
        for measure, by_method in measures.items()
    }
    for media, measures in PAPER_MEANS.items()
}
# Emotion difficulty on the logit scale: joy and surprise easy, fear and disgust hard
# (the paper's human confusion matrices, section 6.1).
_EMOTION_LOGIT = {
    "neutral": 0.3,
    "anger": 0.0,
    "sadness": 0.0,
    "fear": -0.6,
    "disgust": -0.5,
    "happiness": 0.6,
    "surprise": 0.4,
}


@dataclass(frozen=True)
class SimulationEffects:
    """True effects of a simulated study (all keyword, all with paper-shaped defaults).

    ``means[media][measure][method]``: expected mean recognition (0..1) or rating (1..7).
    ``participant_sd``: SD of participants' random intercepts (logit units for
    recognition, rating points for ratings); ``trial_sd``: rating noise per trial;
    ``emotion_logit``: emotion difficulty; ``neutral_bias[method]``: share of wrong answers
    that are "neutral" (the paper saw baseline errors go mostly to neutral).
    """

    means: Mapping = field(default_factory=lambda: _PAPER)
    participant_sd: float = 0.5
    rating_participant_sd: float = 0.5
    trial_sd: float = 1.2
    emotion_logit: Mapping = field(default_factory=lambda: dict(_EMOTION_LOGIT))
    neutral_bias: Mapping = field(
        default_factory=lambda: {
            HUMAN: 0.3,
            "baseline": 0.6,
            "interpolation": 0.3,
            "blendshape": 0.3,
        }
    )


PAPER_EFFECTS = SimulationEffects()


def load_effects(path: str | Path) -> SimulationEffects:
    """Read effects from YAML/JSON: any field of :class:`SimulationEffects`; ``means``
    entries override the defaults one by one."""
    path = Path(path)
    text = read_user_text(path, str(path), MAX_YAML_BYTES, InputError)
    check_yaml_aliases(text, str(path), InputError)
    try:
        raw = yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: cannot read effects: {exc}") from None
    if not isinstance(raw, dict):
        raise ValueError(f"{path}: effects must be a mapping")
    allowed = set(SimulationEffects.__dataclass_fields__)
    unknown = set(raw) - allowed
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {sorted(unknown)}; allowed: {sorted(allowed)}")
    means = {m: {k: dict(v) for k, v in d.items()} for m, d in _PAPER.items()}
    for media, by_measure in (raw.pop("means", None) or {}).items():
        for measure, by_method in by_measure.items():
            for method, value in by_method.items():
                means.setdefault(media, {}).setdefault(measure, {})[method] = float(value)
    return SimulationEffects(means=means, **raw)


def _calibrate_logit(target: float, offsets: np.ndarray, sd: float) -> float:
    """Intercept b with mean over offsets and u~N(0, sd) of expit(b + o + u) = target."""
    nodes, weights = np.polynomial.hermite_e.hermegauss(40)
    weights = weights / weights.sum()

    def mean_p(b: float) -> float:
        return float(
            np.mean([np.sum(weights * special.expit(b + o + sd * nodes)) for o in offsets])
        )

    if not 0 < target < 1:
        raise ValueError(f"recognition targets must be in (0, 1), got {target}")
    return optimize.brentq(lambda b: mean_p(b) - target, -20, 20)


def _calibrate_rating(target: float, sd: float, lo: int, hi: int) -> float:
    """Latent mean μ with E[clip(round(μ + N(0, sd)), lo, hi)] = target."""
    if not lo < target < hi:
        raise ValueError(f"rating targets must be inside ({lo}, {hi}), got {target}")
    cuts = np.arange(lo, hi) + 0.5

    def mean_r(mu: float) -> float:
        return lo + float(np.sum(stats.norm.sf(cuts, mu, sd)))

    return optimize.brentq(lambda mu: mean_r(mu) - target, lo - 10, hi + 10)


@dataclass
class SimulatedStudy:
    """One simulated study as arrays: what :func:`simulate_raw` writes and ``emostudy power``
    analyses without building a table.

    Per participant ``p``: ``conditions[p]`` (a level of the stimulus-kind factor),
    ``order[p]`` (the presented order of the condition's measured trials, indices into
    ``protocol.trials(condition)``), and per presented trial, the practice first:
    ``responses[p]`` (indices into ``RESPONSES``), ``intensity[p]``, ``appeal[p]``,
    ``rt_ms[p]``.
    """

    conditions: list[str]
    order: list[np.ndarray]
    responses: list[np.ndarray]
    intensity: list[np.ndarray]
    appeal: list[np.ndarray]
    rt_ms: list[np.ndarray]


@dataclass(frozen=True)
class _Calibration:
    intercept: dict  # (condition, method) → logit intercept
    latent: dict  # (condition, method, question) → latent rating mean
    offsets: dict  # emotion → logit offset
    scales: dict  # question → (min, max)


def _calibrate(protocol: Protocol, effects: SimulationEffects) -> _Calibration:
    """The intercepts and latent means that give the effects' expected cell means."""
    cond_levels = protocol.levels(protocol.stimulus_kind_by)
    emotions = protocol.levels("emotion")
    offsets = np.array([effects.emotion_logit.get(e, 0.0) for e in emotions])
    scales = {q: protocol.question(q).scale for q in ("intensity", "appeal")}
    total_sd = float(np.hypot(effects.rating_participant_sd, effects.trial_sd))
    intercept, latent = {}, {}
    for media in cond_levels:
        m = effects.means.get(media)
        if m is None:
            raise ValueError(f"effects give no means for {protocol.stimulus_kind_by} '{media}'")
        for method in (HUMAN, *protocol.levels("method")):
            try:
                intercept[media, method] = _calibrate_logit(
                    m["recognition"][method], offsets, effects.participant_sd
                )
                for q, (lo, hi) in scales.items():
                    latent[media, method, q] = _calibrate_rating(m[q][method], total_sd, lo, hi)
            except KeyError as exc:
                raise ValueError(f"effects lack a mean for {media}/{exc.args[0]}") from None
    return _Calibration(intercept, latent, dict(zip(emotions, offsets, strict=True)), scales)


def simulate_study(
    protocol: Protocol,
    n_participants: int = 24,
    seed: int = 7,
    effects: SimulationEffects = PAPER_EFFECTS,
    calibration: _Calibration | None = None,
) -> SimulatedStudy:
    """Draw one study (see :class:`SimulatedStudy`); ``calibration`` may be reused between
    studies of the same protocol and effects."""
    if n_participants < 1:
        raise ValueError("n_participants must be ≥ 1")
    cal = calibration or _calibrate(protocol, effects)
    cond_levels = protocol.levels(protocol.stimulus_kind_by)
    children = np.random.SeedSequence(seed).spawn(n_participants + 1)
    assign = [cond_levels[i % len(cond_levels)] for i in range(n_participants)]
    np.random.default_rng(children[0]).shuffle(assign)
    per_condition: dict[str, dict[str, Any]] = {}
    for c in cond_levels:
        trials = [protocol.practice_trial(c), *protocol.trials(c)]
        emotion = np.array([RESPONSES.index(t.emotion) for t in trials])
        wrong_w = []
        for t in trials:
            bias = effects.neutral_bias.get(t.method, 0.3) if t.emotion != "neutral" else 0
            w = (
                np.array(
                    [
                        bias if r == "neutral" else (1 - bias) / (len(RESPONSES) - 2)
                        for r in RESPONSES
                        if r != t.emotion
                    ]
                )
                if bias
                else np.full(len(RESPONSES) - 1, 1 / (len(RESPONSES) - 1))
            )
            wrong_w.append(np.cumsum(w / w.sum()))
        per_condition[c] = {
            "base": np.array([cal.intercept[c, t.method] + cal.offsets[t.emotion] for t in trials]),
            "latent": {
                q: np.array([cal.latent[c, t.method, q] for t in trials]) for q in cal.scales
            },
            "emotion": emotion,
            "wrong_cdf": np.array(wrong_w),
        }
    out = SimulatedStudy([], [], [], [], [], [])
    for p in range(n_participants):
        rng = np.random.default_rng(children[p + 1])
        c = assign[p]
        cond = per_condition[c]
        u = rng.normal(0, effects.participant_sd)
        v = {q: rng.normal(0, effects.rating_participant_sd) for q in cal.scales}
        order = rng.permutation(len(cond["base"]) - 1)
        shown = np.r_[0, order + 1]  # the practice first, then the order
        n = len(shown)
        right = rng.random(n) < special.expit(cond["base"][shown] + u)
        pick = (cond["wrong_cdf"][shown] < rng.random(n)[:, None]).sum(1)
        pick = np.minimum(pick, len(RESPONSES) - 2)
        wrong = pick + (pick >= cond["emotion"][shown])  # skip the intended emotion
        ratings = {}
        for q, (lo, hi) in cal.scales.items():
            x = cond["latent"][q][shown] + v[q] + rng.normal(0, effects.trial_sd, n)
            ratings[q] = np.clip(np.round(x), lo, hi).astype(int)
        out.conditions.append(c)
        out.order.append(order)
        out.responses.append(np.where(right, cond["emotion"][shown], wrong))
        out.intensity.append(ratings["intensity"])
        out.appeal.append(ratings["appeal"])
        out.rt_ms.append(np.round(rng.lognormal(np.log(3500), 0.35, n), 1))
    return out


def simulate_raw(
    protocol: Protocol,
    n_participants: int = 24,
    seed: int = 7,
    effects: SimulationEffects = PAPER_EFFECTS,
) -> pd.DataFrame:
    """A raw trial table (contract columns + actor, kind) for ``n_participants``.

    Conditions of the assignment factor are balanced (alternating over a seeded order).
    Same arguments → identical table.
    """
    study = simulate_study(protocol, n_participants, seed, effects)
    start = dt.datetime(2026, 1, 5, 9, 0, tzinfo=dt.UTC)
    rows = []
    for p, media in enumerate(study.conditions):
        pid = f"P{p + 1:03d}"
        measured = protocol.trials(media)
        trials = [protocol.practice_trial(media), *(measured[i] for i in study.order[p])]
        clock = start + dt.timedelta(hours=p)
        for index, t in enumerate(trials):
            rt = float(study.rt_ms[p][index])
            presented = clock
            clock = clock + dt.timedelta(milliseconds=rt + 1500)
            rows.append(
                {
                    "participant_id": pid,
                    protocol.stimulus_kind_by: media,
                    **dict(
                        trial_index=index,
                        practice=index == 0,
                        stimulus_id=t.stimulus_id,
                        character=t.character,
                        role=t.role,
                        method=t.method,
                        emotion=t.emotion,
                        response_expression=RESPONSES[study.responses[p][index]],
                        intensity=int(study.intensity[p][index]),
                        appeal=int(study.appeal[p][index]),
                        rt_ms=rt,
                        presented_at=presented.isoformat(timespec="milliseconds"),
                        answered_at=clock.isoformat(timespec="milliseconds"),
                        protocol_id=protocol.id,
                        protocol_version=protocol.version,
                        actor=t.actor,
                        kind=t.kind,
                    ),
                }
            )
            clock += dt.timedelta(milliseconds=500)
    return pd.DataFrame(rows)
