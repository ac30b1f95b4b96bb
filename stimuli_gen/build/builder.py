"""``emostudy stimuli build``: every stimulus a protocol needs, and its manifest.

For each (actor, emotion) take the protocol uses, the human recording (a RAVDESS-layout
folder: video, Live Link Face CSV, 68-point landmarks; generated when none is given) goes
through each method (:mod:`stimuli_gen.methods`). Each character × method × emotion becomes a
24 fps H.264 clip and a still of the apex frame; the human stimuli are the recording itself,
re-timed to 24 fps, and its apex frame. Rendering runs on every core.

Apex rule: the output frame where the take's ARKit weights, summed over the shapes that are
not speech or blinks and smoothed over 5 frames, peak; the middle frame for neutral and
for a photo held (weights that do not move). The
same frame is used for the human still and every method's still (paper 5.2.2: "the same
frame via Faceware, Interpolation, and Blendshape").

The folder is built in a temporary sibling and renamed when complete. A folder whose
manifest records the same inputs (protocol's stimuli, models, assets, recordings, settings:
``inputs_sha256``) and whose files verify is reused as it is.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from emostudy.atomic import atomic_directory
from emostudy.cache import per_process
from emostudy.manifest import needed_stimuli, write_manifest
from emostudy.progress import Progress
from emostudy.vocabulary import HUMAN
from stimuli_gen.build.inputs import (
    INPUT_KINDS,
    find_recordings,
    input_frames,
    read_take,
    tracked_input,
)
from stimuli_gen.build.reuse import inputs_sha256, reusable
from stimuli_gen.humans.arkit import ARKIT_52, BlendshapeTrack
from stimuli_gen.methods.base import OUTPUT_FPS, make_method
from stimuli_gen.methods.models import MODELS_DIR, Models

__all__ = ["BuildSettings", "build_stimuli", "apex_frame", "GENERATOR"]

GENERATOR = {"name": "emostudy.stimuli_gen.build", "version": "1", "seed": 0}
# Shapes that move with speech or blinks, not with the emotion (left out of the apex rule).
_NOT_EXPRESSION = {
    "eyeBlinkLeft",
    "eyeBlinkRight",
    "jawOpen",
    "mouthClose",
    "mouthFunnel",
    "mouthPucker",
}
_EXPRESSION = np.array([n not in _NOT_EXPRESSION for n in ARKIT_52])


@dataclass(frozen=True)
class BuildSettings:
    size: int = 512
    clip_samples: int = 0  # MSAA for clips (H.264 softens edges anyway)
    still_samples: int = 4  # MSAA for stills
    fps: float = OUTPUT_FPS
    seed: int = 0  # of the generated recordings
    keyframe_fps: float | None = None  # Interpolation's keyframe rate (None: the models')
    track: bool = False  # track the videos' faces instead of reading their CSVs


def apex_frame(weights: np.ndarray, emotion: str) -> int:
    """The apex frame of T × 52 weights (see the module docstring)."""
    if emotion == "neutral":
        return len(weights) // 2
    energy = weights[:, _EXPRESSION].sum(1)
    if np.ptp(energy) <= 1e-9:
        # A photo held (--input): no apex in time. The middle frame, as for neutral, where
        # a method with a history (Blendshape's rollout from rest) has settled, not its
        # third frame.
        return len(weights) // 2
    smooth = np.convolve(energy, np.ones(5) / 5, mode="same")
    return int(np.argmax(smooth))


def _render_stimulus(job: dict) -> tuple[int, int]:
    """Worker: write one stimulus file; returns its (width, height)."""
    from stimuli_gen.characters.assets_io import character
    from stimuli_gen.render.renderer import shared_renderer
    from stimuli_gen.render.video import encode_mp4, write_png

    path = Path(job["out"])
    path.parent.mkdir(parents=True, exist_ok=True)
    if job["character"] == HUMAN:
        frames, fps = input_frames(Path(job["recording"]))
        grid = np.minimum(
            np.round(np.arange(job["n_out"]) / job["fps"] * fps).astype(int), len(frames) - 1
        )
        if job["kind"] == "video":
            encode_mp4(frames[grid], path, fps=job["fps"])
        else:
            write_png(frames[grid[job["apex"]]], path)
        return frames.shape[2], frames.shape[1]
    cid = job["character"]
    ch = per_process(("character", cid), lambda: character(cid))
    controls = job["controls"]
    if job["kind"] == "video":
        r = shared_renderer(job["size"], job["clip_samples"])
        # Streamed: ffmpeg encodes each frame while the next is drawn.
        encode_mp4(_clip_frames(ch, r, controls, job["size"]), path, fps=job["fps"])
    else:
        r = shared_renderer(job["size"], job["still_samples"])
        write_png(ch.render(r, controls[job["apex"]]), path)
    return job["size"], job["size"]


def _clip_frames(ch, renderer, controls: np.ndarray, size: int):
    """A clip's frames as the encoder reads them (I420), drawn into one reused array; a
    frame whose controls equal the previous frame's is that frame again (a held pose is
    not drawn twice)."""
    frame = np.empty((size * 3 // 2, size), dtype=np.uint8)
    previous = None
    for c in controls:
        if previous is None or not np.array_equal(c, previous):
            ch.render(renderer, c, out=frame, layout="i420")
        previous = c
        yield frame


def build_stimuli(
    protocol,
    out: str | Path,
    performances: str | Path | None = None,
    models: str | Path = MODELS_DIR,
    settings: BuildSettings = BuildSettings(),
    workers: int | None = None,
    progress: Progress | None = None,
    log: Callable[[str], None] = print,
) -> tuple[Path, bool]:
    """Build (or reuse) the stimulus folder ``out`` for ``protocol``.

    ``performances``: a RAVDESS-layout folder with the takes; ``None`` generates them into
    a sibling folder ``.<out>-performances`` (kept, and reused while complete).
    ``progress`` (:mod:`emostudy.progress`) shows the long loops. Returns ``(out, reused)``.
    """
    from emostudy.parallel import worker_pool
    from stimuli_gen.characters.library import use_library

    out = Path(out)
    if protocol.character_library is not None:
        use_library(protocol.character_library)
    needed = needed_stimuli(protocol)
    takes = {(t.actor, t.emotion) for t in needed}
    performances, recordings = _take_recordings(
        out, performances, takes, settings, workers, progress, log
    )
    models_dir = Path(models)
    inputs = inputs_sha256(needed, models_dir, performances, recordings, settings, GENERATOR)
    old = reusable(out, inputs)
    if old is not None:
        log(f"{out}: inputs unchanged, reusing {len(old.stimuli)} stimuli")
        return out, True
    take_jobs = _take_jobs(needed, recordings, models_dir, settings)
    # One pool for both steps: the workers keep their models, characters and GL contexts.
    with worker_pool(workers) as pool:
        solved = dict(
            zip(sorted(takes), pool.run(_solve_take, take_jobs, progress, "solutions"), strict=True)
        )
        jobs, entries = _stimulus_jobs(needed, solved, recordings, settings)
        with atomic_directory(out) as tmp:
            for job, e in zip(jobs, entries, strict=True):
                job["out"] = str(tmp / e["path"])
            # Clips before stills, so that no worker is left with a long clip at the end.
            order = sorted(range(len(jobs)), key=lambda i: jobs[i]["kind"] != "video")
            done = pool.run(_render_stimulus, [jobs[i] for i in order], progress, "stimuli")
            sizes = [size for _, size in sorted(zip(order, done, strict=True))]
            for e, (w, hgt) in zip(entries, sizes, strict=True):
                e.update(width=w, height=hgt)
            if settings.track:
                _write_tracking(tmp, solved, recordings)
            _write_curves(tmp, needed, solved, settings.fps)
            write_manifest(tmp, entries, GENERATOR, inputs)
    log(f"wrote {len(entries)} stimuli and {out / 'manifest.json'}")
    return out, False


def _take_recordings(
    out: Path,
    performances,
    takes: set,
    settings: BuildSettings,
    workers: int | None,
    progress: Progress | None,
    log,
) -> tuple[Path, dict[tuple[str, str], Path]]:
    """(the performances folder, each take's recording): the given folder's, or generated
    into ``.<out>-performances`` (kept, and reused while complete)."""
    from stimuli_gen.humans.recordings import write_ravdess

    if performances is not None:
        performances = Path(performances)
        recordings = find_recordings(
            performances, takes, tuple(INPUT_KINDS) if settings.track else (".mp4",)
        )
        if settings.track:
            _check_blendshape_inputs(recordings.values(), log)
        return performances, recordings
    performances = out.parent / f".{out.name}-performances"
    try:
        return performances, find_recordings(performances, takes)
    except FileNotFoundError:
        actors = sorted({a for a, _ in takes})
        emotions = sorted({e for _, e in takes})
        log(f"generating {len(actors) * len(emotions)} human recordings in {performances}")
        write_ravdess(
            performances,
            actors,
            emotions,
            ("normal",),
            settings.size,
            settings.seed,
            progress,
            workers,
        )
        return performances, find_recordings(performances, takes)


def _check_blendshape_inputs(paths, log) -> None:
    """Read each blendshape file of ``--input`` once here, before the workers: a malformed
    one stops the build with its name, and shapes a file lacks (MediaPipe has no
    ``tongueOut``) are reported."""
    from stimuli_gen.humans.arkit import read_blendshapes

    for path in paths:
        if INPUT_KINDS.get(Path(path).suffix.lower()) == "blendshapes":
            track = read_blendshapes(path, fps=30.0)
            if track.filled:
                log(f"{Path(path).name}: no {', '.join(track.filled)}; filled with 0")


def _take_jobs(needed, recordings: dict, models_dir: Path, settings: BuildSettings) -> list[dict]:
    """One job per take: its recording and the methods and characters it is needed for."""
    methods_needed = sorted({t.method for t in needed} - {HUMAN})
    characters = sorted({t.character for t in needed} - {HUMAN})
    return [
        {
            "recording": str(recordings[key]),
            "models": str(models_dir),
            "methods": [
                m
                for m in methods_needed
                if any(t.method == m and (t.actor, t.emotion) == key for t in needed)
            ],
            "characters": characters,
            "emotion": key[1],
            "settings": asdict(settings),
        }
        for key in sorted(recordings)
    ]


def _solve_take(
    job: dict,
) -> tuple[int, int, dict[str, dict[str, np.ndarray]], np.ndarray | None, np.ndarray]:
    """Worker: one recording through each method it is needed for; returns the apex frame,
    the number of output frames, {method: {character: frames × controllers}}, for a
    tracked recording which source frames had a face (else ``None``), and its weights at
    the output rate."""
    settings = BuildSettings(**job["settings"])
    models = per_process(("models", job["models"]), lambda: Models(Path(job["models"])))
    solvers = {
        m: per_process(
            (
                "method",
                m,
                job["models"],
                tuple(job["characters"]),
                settings.fps,
                settings.keyframe_fps,
            ),
            functools.partial(make_method, m, models, job["characters"], settings),
        )
        for m in job["methods"]
    }
    found = None
    if settings.track:
        take, found = tracked_input(Path(job["recording"]))
    else:
        take = read_take(Path(job["recording"]))
    w24 = BlendshapeTrack(take.weights, take.fps).resample(settings.fps).weights
    return (
        apex_frame(w24, job["emotion"]),
        len(w24),
        {m: solvers[m].run(take) for m in job["methods"]},
        found,
        w24,
    )


def _write_tracking(folder: Path, solved: dict, recordings: dict) -> None:
    """tracking.json: for each tracked recording, the source frames that had no face."""
    from emostudy.atomic import atomic_write_text

    rows = {}
    for key, (_, _, _, found, _) in sorted(solved.items()):
        missing = np.flatnonzero(~found).tolist()
        rows[Path(recordings[key]).name] = {
            "frames": int(len(found)),
            "frames_without_face": missing,
        }
    atomic_write_text(
        folder / "tracking.json",
        json.dumps({"schema": "emostudy.tracking/1", "recordings": rows}, indent=1) + "\n",
    )


def _write_curves(folder: Path, needed, solved: dict, fps: float) -> None:
    """``curves/<stimulus id>.csv`` for every character stimulus: per output frame (a clip's
    every frame, a still's apex), the take's 52 ARKit weights and the character's controller
    values that drew it (``stimuli export-animation`` reads them)."""
    from stimuli_gen.build.curves import write_curves
    from stimuli_gen.characters.assets_io import character

    names = {}
    for t in needed:
        if t.character == HUMAN:
            continue
        if t.character not in names:
            names[t.character] = character(t.character).rig.names
        apex, _, controls, _, w24 = solved[(t.actor, t.emotion)]
        frames = np.arange(len(w24)) if t.kind == "video" else np.array([apex])
        write_curves(
            folder / "curves" / f"{t.stimulus_id}.csv",
            frames,
            fps,
            w24[frames],
            names[t.character],
            controls[t.method][t.character][frames],
        )


def _stimulus_jobs(
    needed, solved: dict, recordings: dict, settings: BuildSettings
) -> tuple[list[dict], list[dict]]:
    """One render job and one manifest entry per needed stimulus."""
    jobs, entries = [], []
    for t in needed:
        key = (t.actor, t.emotion)
        apex, n_out, controls, *_ = solved[key]
        ext, mime = ("mp4", "video/mp4") if t.kind == "video" else ("png", "image/png")
        rel = f"{t.kind}/{t.stimulus_id}.{ext}"
        job = {
            "kind": t.kind,
            "character": t.character,
            "apex": apex,
            "n_out": n_out,
            "fps": settings.fps,
            "size": settings.size,
            "clip_samples": settings.clip_samples,
            "still_samples": settings.still_samples,
            "recording": str(recordings[key]),
        }
        if t.character != HUMAN:
            job["controls"] = controls[t.method][t.character]
        jobs.append(job)
        entry = {
            "id": t.stimulus_id,
            "kind": t.kind,
            "role": t.role,
            "character": t.character,
            "method": t.method,
            "emotion": t.emotion,
            "actor": t.actor,
            "path": rel,
            "mime": mime,
        }
        if t.kind == "video":
            entry.update(fps=settings.fps, frames=n_out)
        entries.append(entry)
    return jobs, entries
