"""Step 6a. CBD and CCVD (paper section 4): HEVD performances of other actors, their ARKit
weights (CBD) and what solution 1 gives for the same frames (CCVD, the teacher).

Each take is there as performed, then in versions the teacher reads from their own renders:
``region_versions`` with regions of the face left out (``capture.partial``),
``mix_versions`` with regions from another emotion's take of the same actor
(``capture.mixed``) and ``free_versions`` whose expression is random action units
(``performance.random_expression``). Their CCVD is the teacher's reading of a face that
shows part of a prototype, parts of two, or none. The takes as performed are also read by
the front end from their renders (the paper's CBD is a tracker's reading of video);
tracking is the step's costliest part, so the versions are not.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from emostudy.progress import Progress
from emostudy.seeds import rng_for
from emostudy.vocabulary import EMOTIONS
from stimuli_gen.humans.arkit import BlendshapeTrack
from stimuli_gen.humans.performance import Performance, generate, random_expression
from stimuli_gen.methods.base import OUTPUT_FPS, Take
from stimuli_gen.methods.interpolation import Interpolation
from stimuli_gen.methods.models import Models
from stimuli_gen.render.snapshots import human_snapshots
from stimuli_gen.training.steps.run import PRIMARY, Run

__all__ = ["BlendshapeData", "blendshape_data", "teacher_controls", "capture_like"]


@dataclass(frozen=True)
class BlendshapeData:
    """Per take (as performed first, then the versions): its CBD weights at the output
    rate, its CCVD controllers, its actor and name; ``read`` is the front end's reading of
    each take as performed (the versions have none)."""

    cbd: list[np.ndarray]
    ccvd: list[np.ndarray]
    actors: list[str]
    names: list[str]
    read: list[np.ndarray]

    @property
    def performed(self) -> int:
        return len(self.read)


def _take(perf: Performance, inputs=None, landmarks: np.ndarray | None = None) -> Take:
    return Take(
        perf.weights,
        landmarks if landmarks is not None else np.zeros((len(perf.weights), 68, 2)),
        inputs,
        perf.fps,
        f"{perf.actor}-{perf.emotion}-{perf.intensity}-{perf.repetition}",
    )


def _versions(takes: list[Performance], names: list[str], cfg) -> list[tuple[Performance, str]]:
    """The region, then per take its mix and free versions, each with its name."""
    from stimuli_gen.humans.capture import mixed, partial

    out = [
        (
            replace(
                perf,
                weights=partial(
                    perf.weights, rng_for("regions", cfg.seed, name, r), cfg.region_drop
                ),
            ),
            f"{name}-regions{r}",
        )
        for perf, name in zip(takes, names, strict=True)
        for r in range(cfg.region_versions)
    ]
    by_key = {(p.actor, p.emotion, p.repetition): p for p in takes}
    for perf, name in zip(takes, names, strict=True):
        for m in range(cfg.mix_versions):
            rng = rng_for("mix", cfg.seed, name, m)
            other = rng.choice([e for e in EMOTIONS if e not in (perf.emotion, "neutral")])
            donor = by_key[(perf.actor, other, perf.repetition)]
            out.append(
                (replace(perf, weights=mixed(perf.weights, donor.weights, rng)), f"{name}-mix{m}")
            )
        for f in range(cfg.free_versions):
            face = random_expression(rng_for("free", cfg.seed, name, f))
            out.append(
                (
                    generate(
                        perf.actor,
                        perf.emotion,
                        perf.intensity,
                        perf.repetition,
                        cfg.seed,
                        apex=face,
                    ),
                    f"{name}-free{f}",
                )
            )
    return out


def blendshape_data(run: Run) -> BlendshapeData:
    """The takes of ``cfg.hevd_actors``, their versions, CBD, CCVD and the front end's
    readings; their counts into ``run.metrics["databases"]``."""
    cfg = run.cfg
    interp = Interpolation(Models(run.tmp), keyframe_fps=cfg.keyframe_fps)
    takes = [
        generate(a, e, "normal", rep, cfg.seed)
        for a in cfg.hevd_actors
        for e in EMOTIONS
        for rep in range(1, cfg.hevd_repetitions + 1)
    ]
    names = [_take(perf).name for perf in takes]
    versions = _versions(takes, names, cfg)
    n = len(takes)
    takes += [perf for perf, _ in versions]
    names += [name for _, name in versions]
    ccvd = teacher_controls(interp, takes, cfg.workers, run.progress)
    cbd = [BlendshapeTrack(perf.weights, perf.fps).resample(OUTPUT_FPS).weights for perf in takes]
    data = BlendshapeData(
        cbd,
        ccvd,
        [perf.actor for perf in takes],
        names,
        _front_end_readings(run, takes[:n], cbd[:n]),
    )
    run.metrics.setdefault("databases", {}).update(
        {
            "CBD": {
                "takes": n,
                "frames": int(sum(len(w) for w in cbd[:n])),
                "versions_per_take": 2 * (1 + cfg.capture_copies),
                "region_versions": n * cfg.region_versions,
                "mix_versions": n * cfg.mix_versions,
                "free_versions": n * cfg.free_versions,
            },
            "CCVD": {"takes": n, "frames": int(sum(len(c) for c in ccvd[:n]))},
        }
    )
    return data


def teacher_controls(
    interp: Interpolation,
    takes: list[Performance],
    workers: int | None = None,
    progress: Progress | None = None,
) -> list[np.ndarray]:
    """CCVD: the primary's controllers that solution 1 (``interp``) gives each generated
    performance, from its keyframes rendered on the performer and cropped as a
    recording's frames are."""
    key_jobs = [(perf, interp.keyframes(_take(perf))) for perf in takes]
    ids = np.concatenate([[perf.actor] * len(idx) for perf, idx in key_jobs])
    kw = np.concatenate([perf.weights[idx] for perf, idx in key_jobs])
    kh = np.concatenate([perf.head[idx] for perf, idx in key_jobs])
    _, k_pts, k_img = human_snapshots(
        ids, kw, kh, workers, progress, "render HEVD keyframes", faces=True
    )
    ccvd, start = [], 0
    for perf, idx in key_jobs:
        sl = slice(start, start + len(idx))
        start += len(idx)
        grey, pts = k_img[sl], k_pts[sl]
        lm = np.zeros((len(perf.weights), 68, 2))
        lm[idx] = pts
        take = _take(perf, lambda i, g=grey, ix=idx: g[np.searchsorted(ix, i)], lm)
        ccvd.append(interp.run(take)[PRIMARY])
    return ccvd


def _front_end_readings(
    run: Run, takes: list[Performance], cbd: list[np.ndarray]
) -> list[np.ndarray]:
    """What the front end (MediaPipe's mesh and blendshape network) reads from each take
    rendered at the output rate: a user's video reaches the network through this reader.
    A frame where no face is found keeps the last reading."""
    from stimuli_gen.frontend.blendshapes import FaceBlendshapes
    from stimuli_gen.frontend.tracked_renders import tracked_set

    heads = []
    for perf, w in zip(takes, cbd, strict=True):
        t_in = np.arange(len(perf.head)) / perf.fps
        t_out = np.arange(len(w)) / OUTPUT_FPS
        heads.append(np.stack([np.interp(t_out, t_in, perf.head[:, j]) for j in range(3)], 1))
    ids = np.concatenate([[perf.actor] * len(w) for perf, w in zip(takes, cbd, strict=True)])
    points = tracked_set(
        ids,
        np.vstack(cbd),
        np.vstack(heads),
        workers=run.cfg.workers,
        progress=run.progress,
        desc="track HEVD takes",
    )
    read = np.zeros((len(points), 52))
    found = ~np.isnan(points).any(axis=(1, 2))
    read[found] = FaceBlendshapes()(points[found])
    out, start = [], 0
    for w in cbd:
        r, ok = read[start : start + len(w)], found[start : start + len(w)]
        start += len(w)
        for i in range(len(r)):  # hold the last reading where no face was found
            if not ok[i]:
                r[i] = r[i - 1] if i else 0.0
        out.append(r)
    run.metrics["front_end_readings"] = {
        "frames": int(len(points)),
        "without_a_face": int((~found).sum()),
    }
    return out


def capture_like(
    weights: list[np.ndarray], names: list[str], copies: int, seed: int
) -> list[list[np.ndarray]]:
    """For each take, ``copies`` capture-like versions of its weights
    (:func:`stimuli_gen.humans.capture.realistic`, the measured statistics: another person
    and device), seeded by the take's name."""
    from stimuli_gen.humans.capture import load_stats, realistic

    stats = load_stats()
    return [
        [realistic(w, OUTPUT_FPS, rng_for("cbd", seed, name, c), stats) for c in range(copies)]
        for w, name in zip(weights, names, strict=True)
    ]
