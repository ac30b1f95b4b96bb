"""Render human performances into a RAVDESS-layout folder.

``Actor_XX/02-01-EE-II-02-RR-XX.mp4`` (video only, speech, statement 2; RAVDESS codes for
emotion and intensity; odd actors male), each beside ``<stem>.csv`` (its Live Link Face CSV)
and ``<stem>.landmarks.csv`` (per frame, the 68 points in pixels: ``frame, x0, y0, …``).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from emostudy.atomic import atomic_directory, atomic_write_text
from emostudy.parallel import run_jobs
from emostudy.progress import Progress
from emostudy.vocabulary import EMOTIONS
from stimuli_gen.characters.landmarks import landmark_vertices
from stimuli_gen.humans.identities import identity
from stimuli_gen.humans.performance import Performance, generate, write_livelinkface
from stimuli_gen.humans.ravdess import ravdess_name
from stimuli_gen.render.renderer import Renderer, shared_renderer
from stimuli_gen.render.video import encode_mp4

__all__ = ["render_performance", "write_ravdess"]


def render_performance(
    perf: Performance, renderer: Renderer, actor=None
) -> tuple[np.ndarray, np.ndarray]:
    """(T × H × W × 3 frames, T × 68 × 2 landmarks) of a performance on its actor's face."""
    actor = actor or identity(perf.actor)
    lm = landmark_vertices(actor.mesh)
    frames, points = [], []
    for f in range(len(perf.weights)):
        targets, joints = actor.shapes(perf.weights[f])
        yaw, pitch, roll = perf.head[f]
        joints.update(headYaw=yaw, headPitch=pitch, headRoll=roll)
        pos = actor.mesh.pose(targets, joints)
        frames.append(renderer.render(pos, actor.mesh.colors, actor.mesh.faces))
        points.append(renderer.project(pos[lm]))
    return np.stack(frames), np.stack(points)


def _landmarks_csv(points: np.ndarray) -> str:
    header = ["frame"] + [f"{a}{k}" for k in range(points.shape[1]) for a in ("x", "y")]
    rows = [",".join(header)]
    for f, p in enumerate(points):
        rows.append(",".join([str(f)] + [f"{v:.2f}" for v in p.reshape(-1)]))
    return "\n".join(rows) + "\n"


def _record(job: tuple) -> Path:
    """Worker: render and write one recording (mp4, Live Link Face CSV, landmarks)."""
    folder, a, e, i, size, seed = job
    perf = generate(a, e, i, 1, seed)
    # Clips without MSAA: twice as fast, and H.264 softens the edges anyway.
    frames, points = render_performance(perf, shared_renderer(size, samples=0), identity(a))
    stem = ravdess_name("video", "speech", e, i, 2, 1, a)
    folder = Path(folder) / f"Actor_{a}"
    folder.mkdir(exist_ok=True)
    encode_mp4(frames, folder / f"{stem}.mp4", fps=perf.fps)
    write_livelinkface(perf, folder / f"{stem}.csv")
    atomic_write_text(folder / f"{stem}.landmarks.csv", _landmarks_csv(points))
    return Path(f"Actor_{a}") / f"{stem}.mp4"


def write_ravdess(
    out: str | Path,
    actors: Iterable[str] = ("01", "02", "03", "04"),
    emotions: Iterable[str] = EMOTIONS,
    intensities: Iterable[str] = ("normal", "strong"),
    size: int = 512,
    seed: int = 0,
    progress: Progress | None = None,
    workers: int | None = None,
) -> list[Path]:
    """Generate, render and write every recording; the folder is replaced whole.

    Actors 01–04 are the authored ones; any other two-digit id is a generated identity
    (``humans.identity``). ``progress`` shows the finished recordings.
    """
    jobs = [
        (a, e, i)
        for a in actors
        for e in emotions
        for i in intensities
        if not (e == "neutral" and i == "strong")
    ]
    out = Path(out)
    with atomic_directory(out) as tmp:
        for a in dict.fromkeys(a for a, _, _ in jobs):
            (tmp / f"Actor_{a}").mkdir(exist_ok=True)
        done = run_jobs(
            _record,
            [(str(tmp), a, e, i, size, seed) for a, e, i in jobs],
            workers,
            progress,
            "recordings",
        )
    return [out / rel for rel in done]
