"""What real ARKit captures look like, measured, and CBD made to look like them.

Our performances are clean: zero at rest, the same gain on both sides, no tracking noise. A
capture of a real person is not (issue 14): weights at rest that are not zero, a gain of
its own per person, asymmetry, speech, blinks and frame-to-frame noise. :func:`measure`
puts numbers on each from capture tracks; ``scripts/capture_stats.py`` runs it on the real
captures we have and commits the result (``capture_stats.json``, beside this module), and
:func:`realistic` draws a capture-like version of a clean track from those numbers. The
Blendshape network trains on those versions (docs/methods.md, "CBD").
"""

from __future__ import annotations

import json
from collections.abc import Set
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from stimuli_gen.humans.arkit import ARKIT_52

__all__ = [
    "CaptureStats",
    "measure",
    "realistic",
    "partial",
    "mixed",
    "STATS_FILE",
    "load_stats",
    "PAIRS",
    "REGIONS",
]

STATS_FILE = Path(__file__).resolve().parent / "capture_stats.json"
_IDX = {n: i for i, n in enumerate(ARKIT_52)}
# Left/right pairs (…Left/…Right and …_L/…_R spellings are all ARKit's `Left`/`Right`).
PAIRS = tuple((_IDX[n], _IDX[n[:-4] + "Right"]) for n in ARKIT_52 if n.endswith("Left"))
_BLINK = (_IDX["eyeBlinkLeft"], _IDX["eyeBlinkRight"])
_JAW = _IDX["jawOpen"]
# The face's regions, as a person may move one and not another: the angry woman of a py-feat
# photo lowers her brows and presses her lips, where our anger also raises the upper lip.
_PREFIXES = {
    "brows": ("brow",),
    "lids": ("eyeBlink", "eyeSquint", "eyeWide"),
    "cheeks": ("cheek", "nose"),
    "corners": ("mouthSmile", "mouthFrown", "mouthDimple", "mouthStretch"),
    "lips": (
        "mouthUpperUp",
        "mouthLowerDown",
        "mouthRoll",
        "mouthShrug",
        "mouthPress",
        "mouthFunnel",
        "mouthPucker",
        "mouthClose",
        "mouthLeft",
        "mouthRight",
    ),
    "jaw": ("jaw",),
}
REGIONS = {
    g: tuple(i for i, n in enumerate(ARKIT_52) if n.startswith(p)) for g, p in _PREFIXES.items()
}
ACTIVE = 0.1  # a channel moves in a take when its 95th − 10th percentile exceeds it


@dataclass
class CaptureStats:
    """Per channel (ARKit-52 order) unless said otherwise; every number from real tracks."""

    sources: list[str]
    rest_mean: list[float]  # the resting level: a take's 10th percentile, mean over takes
    rest_sd: list[float]  # …its SD over takes
    log_gain_sd: float  # SD over takes of log(95th − 10th percentile), active channels
    asymmetry_sd: float  # SD of (L − R) / (L + R) over frames where a pair is active
    noise_sd: list[float]  # SD of w − its 5-frame running median
    blinks_per_s: float  # eyeBlink crossings of 0.5 (both eyes' mean)
    speech_jaw_sd: float  # SD of jawOpen minus its 0.5 s running mean, in speech takes
    active_channels: float  # weights that move in a take (span above ACTIVE), mean…
    active_channels_sd: float  # …and SD over takes

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=1) + "\n"


def load_stats(path: str | Path = STATS_FILE) -> CaptureStats:
    return CaptureStats(**json.loads(Path(path).read_text(encoding="utf-8")))


def _running(x: np.ndarray, k: int, fn) -> np.ndarray:
    """``fn`` over a centred window of ``k`` frames (edges padded by repetition)."""
    pad = np.pad(x, ((k // 2, k - 1 - k // 2), (0, 0)), mode="edge")
    win = np.lib.stride_tricks.sliding_window_view(pad, k, axis=0)
    return fn(win, axis=-1)


def measure(
    tracks: dict[str, np.ndarray], fps: float, speech: Set[str] = frozenset()
) -> CaptureStats:
    """The statistics of capture tracks (name → T × 52 at ``fps``); ``speech`` names the
    tracks in which the person speaks."""
    if not tracks:
        raise ValueError("no capture tracks to measure")
    rest_rows: list[np.ndarray] = []
    span_rows: list[np.ndarray] = []
    asym: list[float] = []
    noise: list[np.ndarray] = []
    jaw: list[float] = []
    active: list[int] = []
    blinks, seconds = 0, 0.0
    for name, w in tracks.items():
        w = np.asarray(w, float)
        if w.ndim != 2 or w.shape[1] != len(ARKIT_52) or len(w) < 5:
            raise ValueError(f"{name}: need T × 52 weights with T ≥ 5, got {w.shape}")
        lo, hi = np.percentile(w, 10, axis=0), np.percentile(w, 95, axis=0)
        rest_rows.append(lo)
        span_rows.append(np.where(hi - lo > ACTIVE, hi - lo, np.nan))
        active.append(int(np.sum(hi - lo > ACTIVE)))
        for a, b in PAIRS:
            s = w[:, a] + w[:, b]
            on = s > 2 * ACTIVE
            asym.extend(((w[on, a] - w[on, b]) / s[on]).tolist())
        noise.append((w - _running(w, 5, np.median)).std(0))
        eye = w[:, _BLINK].mean(1) > 0.5
        blinks += int(np.sum(eye[1:] & ~eye[:-1]))
        seconds += len(w) / fps
        if name in speech:
            k = max(3, int(round(fps / 2)))
            jaw.append(float((w[:, _JAW] - _running(w[:, [_JAW]], k, np.mean)[:, 0]).std()))
    rests, spans = np.array(rest_rows), np.array(span_rows)
    with np.errstate(invalid="ignore"):
        logs = np.log(spans)
        per_channel = [np.nanstd(c) for c in logs.T if np.sum(~np.isnan(c)) >= 2]
    return CaptureStats(
        sources=sorted(tracks),
        rest_mean=rests.mean(0).round(4).tolist(),
        rest_sd=rests.std(0).round(4).tolist(),
        log_gain_sd=round(float(np.mean(per_channel)) if per_channel else 0.0, 4),
        asymmetry_sd=round(float(np.std(asym)) if asym else 0.0, 4),
        noise_sd=np.mean(noise, 0).round(4).tolist(),
        blinks_per_s=round(blinks / seconds, 4),
        speech_jaw_sd=round(float(np.mean(jaw)) if jaw else 0.0, 4),
        active_channels=round(float(np.mean(active)), 4),
        active_channels_sd=round(float(np.std(active)), 4),
    )


def _moving(w: np.ndarray) -> np.ndarray:
    lo, hi = np.percentile(w, 10, axis=0), np.percentile(w, 95, axis=0)
    return hi - lo > ACTIVE


def _coactive(
    w: np.ndarray, fps: float, rng: np.random.Generator, stats: CaptureStats
) -> np.ndarray:
    """Weights that move in a real take but not in ours: a real face moves more of the 52
    at once (21–32 in the measured takes, against about 15 in a generated one), e.g.
    mouthUpperUp with a broad smile, the eyes looking down while crying. Enough idle
    weights start to move to reach a drawn count: each follows the take's own expression
    (how far its most active weight is from rest) or a slow motion of its own."""
    t, n = w.shape
    target = int(round(rng.normal(stats.active_channels, stats.active_channels_sd)))
    idle = np.flatnonzero(~_moving(w))
    idle = idle[~np.isin(idle, (*_BLINK, _JAW))]
    k = int(np.clip(target - (n - len(idle)), 0, len(idle)))
    extra = np.zeros_like(w)
    if k == 0:
        return extra
    expressive = np.setdiff1d(np.arange(n), (*_BLINK, _JAW))
    env = w[:, expressive].max(1)
    env = env / env.max() if env.max() > ACTIVE else np.zeros(t)
    time = np.arange(t) / fps
    for c in rng.choice(idle, k, replace=False):
        f, phase = rng.uniform(0.1, 0.6), rng.uniform(0, 2 * np.pi)
        own = 0.5 - 0.5 * np.cos(2 * np.pi * f * time + phase)
        mix = rng.random()
        extra[:, c] = rng.uniform(2 * ACTIVE, 0.8) * (mix * env + (1 - mix) * own)
    return extra


def realistic(
    weights: np.ndarray, fps: float, rng: np.random.Generator, stats: CaptureStats
) -> np.ndarray:
    """One capture-like version of a clean T × 52 track: the weights that move along with
    the expression (:func:`_coactive`), a person's resting levels and gain, a bias to one
    side, extra blinks and speech at the measured rates, and noise. Each draw is a
    different "person and device"; the expression underneath is the same."""
    w = np.asarray(weights, float).copy()
    t = len(w)
    n = w.shape[1]
    w += _coactive(w, fps, rng, stats)
    gain = np.exp(rng.normal(0.0, stats.log_gain_sd, n))
    for a, b in PAIRS:
        bias = rng.normal(0.0, stats.asymmetry_sd)
        gain[a] *= 1 + bias
        gain[b] *= 1 - bias
    rest = np.clip(rng.normal(stats.rest_mean, stats.rest_sd), 0.0, 0.9)
    time = np.arange(t) / fps
    # Extra blinks (a Poisson process at the measured rate), 0.1 s wide.
    extra = np.zeros(t)
    at = rng.exponential(1 / max(stats.blinks_per_s, 1e-6))
    while at < t / fps:
        extra = np.maximum(extra, np.exp(-0.5 * ((time - at) / 0.05) ** 2))
        at += rng.exponential(1 / max(stats.blinks_per_s, 1e-6))
    # Speech-like jaw motion at 3–6 syllables a second, in one stretch of the take.
    jaw = np.zeros(t)
    if stats.speech_jaw_sd > 0 and rng.random() < 0.5:
        start, length = rng.uniform(0, t / fps / 2), rng.uniform(1.0, t / fps)
        on = (time >= start) & (time < start + length)
        rate = rng.uniform(3, 6)
        jaw[on] = (
            (0.5 - 0.5 * np.cos(2 * np.pi * rate * (time[on] - start))) * stats.speech_jaw_sd * 2.0
        )
    w = w * gain
    w[:, _BLINK[0]] = np.maximum(w[:, _BLINK[0]], extra)
    w[:, _BLINK[1]] = np.maximum(w[:, _BLINK[1]], extra)
    w[:, _JAW] += jaw
    w = rest + (1 - rest) * np.clip(w, 0.0, 1.0)
    w += rng.normal(0.0, 1.0, w.shape) * np.asarray(stats.noise_sd)
    return np.clip(w, 0.0, 1.0)


def partial(weights: np.ndarray, rng: np.random.Generator, drop: float) -> np.ndarray:
    """A clean T × 52 track with some of the face's regions (:data:`REGIONS`) left out: a
    rate r ~ U(0, ``drop``) is drawn, then each region that moves in the take is put at
    rest with probability r (one of them is always kept), the kept ones at a gain
    U(0.6, 1). Gaze and the tongue are kept: the same emotion, shown with fewer regions."""
    w = np.asarray(weights, float).copy()
    moving = _moving(w)
    active = [idx for idx in REGIONS.values() if moving[list(idx)].any()]
    if not active:
        return w
    out = rng.random(len(active)) < rng.uniform(0.0, drop)
    if out.all():
        out[rng.integers(len(active))] = False
    for idx, gone in zip(active, out, strict=True):
        w[:, idx] *= 0.0 if gone else rng.uniform(0.6, 1.0)
    return w


def mixed(
    weights: np.ndarray, donor: np.ndarray, rng: np.random.Generator, share: float = 0.5
) -> np.ndarray:
    """A clean T × 52 track with some of its regions (:data:`REGIONS`) taken from another
    take of the same length (``donor``, another emotion of the same performer): each region
    that moves in either is the donor's with probability ``share``, and at least one
    region comes from each take. A real face need not show one prototype: the angry
    woman of a py-feat photo lowers her brows, squints and raises her chin, which our
    prototypes give to anger, happiness and sadness. Gaze and the tongue are kept."""
    w = np.asarray(weights, float).copy()
    donor = np.asarray(donor, float)
    if donor.shape != w.shape:
        raise ValueError(f"donor take {donor.shape} is not the take's shape {w.shape}")
    moving = _moving(w) | _moving(donor)
    active = [list(idx) for idx in REGIONS.values() if moving[list(idx)].any()]
    if len(active) < 2:
        return w
    take = rng.random(len(active)) < share
    if take.all() or not take.any():  # flip one: some of each take
        take[rng.integers(len(active))] = not take.all()
    for idx, theirs in zip(active, take, strict=True):
        if theirs:
            w[:, idx] = donor[:, idx]
    return w
