"""``emostudy stimuli build``: every stimulus a protocol needs, and its manifest.

For each (actor, emotion) take the protocol uses, the human recording (a RAVDESS-layout
folder: video, Live Link Face CSV, 68-point landmarks; generated when none is given) goes
through the three methods (``solutions.py``). Each character × method × emotion becomes a
24 fps H.264 clip and a still of the apex frame; the human stimuli are the recording itself,
re-timed to 24 fps, and its apex frame. Rendering runs on every core.

Apex rule: the output frame where the take's ARKit weights, summed over the shapes that are
not speech or blinks and smoothed over 5 frames, peak; the middle frame for neutral. The
same frame is used for the human still and every method's still (paper 5.2.2: "the same
frame via Faceware, Interpolation, and Blendshape").

The folder is built in a temporary sibling and renamed when complete. A folder whose
manifest records the same inputs (protocol's stimuli, models, assets, recordings, settings:
``inputs_sha256``) and whose files verify is reused as it is.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from emostudy._io import atomic_directory
from emostudy.manifest import ManifestError, load_manifest, needed_stimuli, write_manifest
from stimuli_gen.arkit import ARKIT_52, BlendshapeTrack, read_livelinkface
from stimuli_gen.characters import ASSETS
from stimuli_gen.ravdess import ravdess_name, scan_ravdess
from stimuli_gen.solutions import (
    MODELS_DIR,
    OUTPUT_FPS,
    Baseline,
    Blendshape,
    Interpolation,
    Models,
    Take,
)

__all__ = ["BuildSettings", "build_stimuli", "apex_frame", "read_take", "GENERATOR",
           "RecordingError"]

GENERATOR = {"name": "emostudy.stimuli_gen.build", "version": "1", "seed": 0}
# Shapes that move with speech or blinks, not with the emotion (left out of the apex rule).
_NOT_EXPRESSION = {"eyeBlinkLeft", "eyeBlinkRight", "jawOpen", "mouthClose", "mouthFunnel",
                   "mouthPucker"}
_EXPRESSION = np.array([n not in _NOT_EXPRESSION for n in ARKIT_52])


class RecordingError(ValueError):
    """A recording of the performances folder that cannot be read (names the file)."""


@dataclass(frozen=True)
class BuildSettings:
    size: int = 512
    clip_samples: int = 0          # MSAA for clips (H.264 softens edges anyway)
    still_samples: int = 4         # MSAA for stills
    fps: float = OUTPUT_FPS
    seed: int = 0                  # of the generated recordings
    keyframe_fps: float | None = None   # Interpolation's keyframe rate (None: the models')
    track: bool = False            # track the videos' faces instead of reading their CSVs


def apex_frame(weights: np.ndarray, emotion: str) -> int:
    """The apex frame of T × 52 weights (see the module docstring)."""
    if emotion == "neutral":
        return len(weights) // 2
    energy = weights[:, _EXPRESSION].sum(1)
    smooth = np.convolve(energy, np.ones(5) / 5, mode="same")
    return int(np.argmax(smooth))


def read_take(mp4: Path, fps: float = 30.0) -> tuple[Take, np.ndarray]:
    """A recording of a RAVDESS-layout folder as a ``Take`` (+ its decoded frames).

    Beside ``X.mp4`` it needs ``X.csv`` (Live Link Face) and ``X.landmarks.csv``.
    """
    from stimuli_gen.snapshots import classifier_input
    from stimuli_gen.video import read_frames

    csv, lm_csv = mp4.with_suffix(".csv"), mp4.with_name(mp4.stem + ".landmarks.csv")
    for f in (csv, lm_csv):
        if not f.is_file():
            raise FileNotFoundError(f"{f}: missing beside {mp4.name} (each recording needs its "
                                    "Live Link Face CSV and its landmarks CSV)")
    frames, video_fps = read_frames(mp4)
    track = read_livelinkface(csv, fps=video_fps)
    try:
        rows = np.loadtxt(lm_csv, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as exc:
        raise RecordingError(f"{lm_csv}: not a landmarks CSV (frame, x0, y0, … x67, y67): "
                             f"{exc}") from None
    if rows.shape[1] != 1 + 136:
        raise RecordingError(f"{lm_csv}: expected frame + 68 x/y pairs per row, got "
                             f"{rows.shape[1]} columns")
    if not np.isfinite(rows).all():
        bad = int(np.argwhere(~np.isfinite(rows))[0][0]) + 2
        raise RecordingError(f"{lm_csv}:row {bad}: a landmark is NaN or infinite")
    n = min(len(frames), track.n_frames, len(rows))
    landmarks = rows[:n, 1:].reshape(n, 68, 2)
    take = Take(track.weights[:n], landmarks, lambda idx: classifier_input(frames[idx]),
                video_fps, mp4.stem)
    return take, frames[:n]


def _hash_files(h, root: Path, paths: list[Path]) -> None:
    for p in sorted(paths):
        h.update(str(p.relative_to(root)).encode())
        h.update(hashlib.sha256(p.read_bytes()).digest())


_WORKER: dict = {}


def _render_stimulus(job: dict) -> tuple[int, int]:
    """Worker: write one stimulus file; returns its (width, height)."""
    from stimuli_gen.assets_io import character
    from stimuli_gen.render import shared_renderer
    from stimuli_gen.video import encode_mp4, write_png

    path = Path(job["out"])
    path.parent.mkdir(parents=True, exist_ok=True)
    if job["character"] == "human":
        frames, fps = _input_frames(Path(job["recording"]))
        grid = np.minimum(np.round(np.arange(job["n_out"]) / job["fps"] * fps).astype(int),
                          len(frames) - 1)
        if job["kind"] == "video":
            encode_mp4(frames[grid], path, fps=job["fps"])
        else:
            write_png(frames[grid[job["apex"]]], path)
        return frames.shape[2], frames.shape[1]
    cid = job["character"]
    if ("character", cid) not in _WORKER:
        _WORKER[("character", cid)] = character(cid)
    ch = _WORKER[("character", cid)]
    controls = job["controls"]
    if job["kind"] == "video":
        r = shared_renderer(job["size"], job["clip_samples"])
        frames = np.stack([ch.render(r, c) for c in controls])
        encode_mp4(frames, path, fps=job["fps"])
    else:
        r = shared_renderer(job["size"], job["still_samples"])
        write_png(ch.render(r, controls[job["apex"]]), path)
    return job["size"], job["size"]


# What ``--input`` reads, best first when a take has several: a video is tracked, a photo
# is tracked once and held, a Live Link Face CSV alone is rendered on the take's actor.
INPUT_KINDS = {".mp4": "video", ".mov": "video", ".mkv": "video", ".webm": "video",
               ".avi": "video", ".png": "photo", ".jpg": "photo", ".jpeg": "photo",
               ".csv": "blendshapes"}
STILL_SECONDS = 3.5                 # how long a photo or a CSV-less still is held


def _recordings(folder: Path, takes: set[tuple[str, str]],
                extensions: tuple[str, ...] = (".mp4",)) -> dict[tuple[str, str], Path]:
    """The normal-intensity, statement-2, first-repetition recording of each (actor,
    emotion); with several ``extensions``, the first in that order."""
    rank = {e: k for k, e in enumerate(extensions)}
    found: dict[tuple[str, str], Path] = {}
    for r in scan_ravdess(folder, modality="video", intensity="normal", statement=2,
                          repetition=1, extensions=extensions):
        key = (r.actor, r.emotion)
        if key not in found or rank[r.path.suffix.lower()] < rank[found[key].suffix.lower()]:
            found[key] = r.path
    missing = sorted(takes - set(found))
    if missing:
        names = [ravdess_name("video", "speech", e, "normal", 2, 1, a) + extensions[0]
                 for a, e in missing[:5]]
        raise FileNotFoundError(f"{folder}: no recording for {len(missing)} take(s) the protocol "
                                f"needs, e.g. {', '.join(names)}")
    return {k: found[k] for k in takes}


def build_stimuli(protocol, out: str | Path, performances: str | Path | None = None,
                  models: str | Path = MODELS_DIR, settings: BuildSettings = BuildSettings(),
                  workers: int | None = None, progress: Callable | None = None,
                  log: Callable[[str], None] = print) -> tuple[Path, bool]:
    """Build (or reuse) the stimulus folder ``out`` for ``protocol``.

    ``performances``: a RAVDESS-layout folder with the takes; ``None`` generates them into
    a sibling folder ``.<out>-performances`` (kept, and reused while complete).
    ``progress(stream, desc, total)`` wraps long loops. Returns ``(out, reused)``.
    """
    from emostudy.parallel import labelled, worker_pool
    from stimuli_gen.recordings import write_ravdess

    out = Path(out)
    needed = needed_stimuli(protocol)
    takes = {(t.actor, t.emotion) for t in needed}
    if performances is None:
        performances = out.parent / f".{out.name}-performances"
        try:
            recordings = _recordings(performances, takes)
        except FileNotFoundError:
            actors = sorted({a for a, _ in takes})
            emotions = sorted({e for _, e in takes})
            log(f"generating {len(actors) * len(emotions)} human recordings in {performances}")
            write_ravdess(performances, actors, emotions, ("normal",), settings.size,
                          settings.seed, labelled(progress, "recordings"), workers)
            recordings = _recordings(performances, takes)
    else:
        performances = Path(performances)
        recordings = _recordings(performances, takes,
                                 tuple(INPUT_KINDS) if settings.track else (".mp4",))
    models_dir = Path(models)
    h = hashlib.sha256()
    h.update(json.dumps({"generator": GENERATOR, "settings": asdict(settings),
                         "stimuli": [t.stimulus_id for t in needed]}).encode())
    _hash_files(h, models_dir, [p for p in models_dir.iterdir() if p.is_file()])
    _hash_files(h, ASSETS, [p for p in ASSETS.rglob("*") if p.is_file()])
    if settings.track:
        from stimuli_gen.tracker import TRACKER_DIR

        _hash_files(h, TRACKER_DIR, [p for p in TRACKER_DIR.iterdir() if p.is_file()])
    rec_files = [p for mp4 in recordings.values()
                 for p in ((mp4,) if settings.track else
                           (mp4, mp4.with_suffix(".csv"),
                            mp4.with_name(mp4.stem + ".landmarks.csv")))]
    _hash_files(h, performances, rec_files)
    inputs = h.hexdigest()
    if (out / "manifest.json").is_file():
        try:
            old = load_manifest(out, verify=True)
            if old.inputs_sha256 == inputs:
                log(f"{out}: inputs unchanged, reusing {len(old.stimuli)} stimuli")
                return out, True
        except ManifestError:
            pass
    methods_needed = sorted({t.method for t in needed} - {"human"})
    characters = sorted({t.character for t in needed} - {"human"})
    take_jobs = [{"recording": str(recordings[key]), "models": str(models_dir),
                  "methods": [m for m in methods_needed
                              if any(t.method == m and (t.actor, t.emotion) == key
                                     for t in needed)],
                  "characters": characters, "emotion": key[1],
                  "settings": asdict(settings)} for key in sorted(takes)]
    # One pool for both steps: the workers keep their models, characters and GL contexts.
    with worker_pool(workers) as pool:
        solved = dict(zip(sorted(takes), pool.run(_solve_take, take_jobs,
                                                  labelled(progress, "solutions")),
                          strict=True))
        jobs, entries = _stimulus_jobs(needed, solved, recordings, settings)
        with atomic_directory(out) as tmp:
            for job, e in zip(jobs, entries, strict=True):
                job["out"] = str(tmp / e["path"])
            # Clips before stills, so that no worker is left with a long clip at the end.
            order = sorted(range(len(jobs)), key=lambda i: jobs[i]["kind"] != "video")
            done = pool.run(_render_stimulus, [jobs[i] for i in order],
                            labelled(progress, "stimuli"))
            sizes = [size for _, size in sorted(zip(order, done, strict=True))]
            for e, (w, hgt) in zip(entries, sizes, strict=True):
                e.update(width=w, height=hgt)
            if settings.track:
                _write_tracking(tmp, solved, recordings)
            write_manifest(tmp, entries, GENERATOR, inputs)
    log(f"wrote {len(entries)} stimuli and {out / 'manifest.json'}")
    return out, False


def _solve_take(job: dict) -> tuple[int, int, dict[str, dict[str, np.ndarray]]]:
    """Worker: one recording through each method it is needed for; returns the apex frame,
    the number of output frames and {method: {character: frames × controllers}}."""
    settings = BuildSettings(**job["settings"])
    if ("models", job["models"]) not in _WORKER:
        _WORKER[("models", job["models"])] = Models(Path(job["models"]))
    models = _WORKER[("models", job["models"])]
    makers = {"baseline": lambda: Baseline(job["characters"], settings.fps),
              "interpolation": lambda: Interpolation(models, settings.keyframe_fps,
                                                     fps=settings.fps),
              "blendshape": lambda: Blendshape(models, fps=settings.fps)}
    solvers = {}
    for m in job["methods"]:
        key = ("solver", m, job["models"], tuple(job["characters"]), job["settings"]["fps"],
               job["settings"]["keyframe_fps"])
        if key not in _WORKER:
            _WORKER[key] = makers[m]()
        solvers[m] = _WORKER[key]
    found = None
    if settings.track:
        take, found = _tracked(Path(job["recording"]))
    else:
        take, _ = read_take(Path(job["recording"]))
    w24 = BlendshapeTrack(take.weights, take.fps).resample(settings.fps).weights
    return (apex_frame(w24, job["emotion"]), len(w24),
            {m: solvers[m].run(take) for m in job["methods"]}, found)


def _input_frames(path: Path) -> tuple[np.ndarray, float]:
    """(frames, fps) of an input recording: a video decoded, a photo held for
    ``STILL_SECONDS`` at 30 fps, a Live Link Face CSV rendered on the take's actor. An odd
    width or height loses its last column or row (H.264 in yuv420p needs even sizes)."""
    from stimuli_gen.video import read_frames

    kind = INPUT_KINDS.get(path.suffix.lower(), "video")
    if kind == "video":
        frames, fps = read_frames(path)
    elif kind == "photo":
        from PIL import Image

        try:
            img = np.asarray(Image.open(path).convert("RGB"))
        except OSError as exc:
            raise RecordingError(f"{path}: not an image: {exc}") from None
        frames, fps = np.repeat(img[None], round(STILL_SECONDS * 30), axis=0), 30.0
    else:
        frames, fps = _rendered_csv(path)[0], 30.0
    h, w = frames.shape[1:3]
    return frames[:, :h - h % 2, :w - w % 2], fps


def _rendered_csv(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(frames, 68 landmarks, weights) of a Live Link Face CSV on its take's actor (an
    authored actor 01–04, else a generated identity), at 30 fps and 512²."""
    from stimuli_gen.performance import Performance
    from stimuli_gen.ravdess import parse_ravdess_name
    from stimuli_gen.recordings import render_performance
    from stimuli_gen.render import shared_renderer

    cached = _WORKER.get("csv")
    if cached is None or cached[0] != path:          # one take kept: its frames are big
        name = parse_ravdess_name(path)
        track = read_livelinkface(path, fps=30.0)
        perf = Performance(name.actor, name.emotion, "normal", 1, track.weights,
                           np.zeros((track.n_frames, 3)), 0, 30.0)
        frames, marks = render_performance(perf, shared_renderer(512, 4))
        cached = _WORKER["csv"] = (path, frames, marks, track.weights)
    return cached[1:]


def _tracked(path: Path):
    """A ``--input`` recording as a take: a video through the face tracker, a photo tracked
    once and held, a CSV rendered on its actor (docs/frontend.md). Returns (take, found)."""
    from stimuli_gen.frontend import ArkitRegressor, tracked_take
    from stimuli_gen.snapshots import classifier_input

    kind = INPUT_KINDS.get(path.suffix.lower(), "video")
    if kind == "blendshapes":
        frames, marks, weights = _rendered_csv(path)
        take = Take(weights, marks, lambda idx: classifier_input(frames[idx]), 30.0, path.stem)
        return take, np.ones(len(weights), dtype=bool)
    if "tracker" not in _WORKER:
        from stimuli_gen.tracker import FaceTracker

        _WORKER["tracker"] = (FaceTracker(), ArkitRegressor())
    tracker, regressor = _WORKER["tracker"]
    frames, fps = _input_frames(path)
    try:
        if kind == "photo":
            # One picture has no neutral frame of its own: the training faces' mean.
            one, found = tracked_take(frames[:1], fps, path.stem, tracker, regressor,
                                      reference="mean")
            n = len(frames)
            take = Take(np.repeat(one.weights, n, 0), np.repeat(one.landmarks, n, 0),
                        lambda idx: one.inputs(np.zeros(len(idx), dtype=int)), fps, path.stem)
            return take, np.repeat(found, n)
        return tracked_take(frames, fps, path.stem, tracker, regressor)
    except ValueError as exc:
        raise RecordingError(f"{path}: {exc}") from None


def _write_tracking(folder: Path, solved: dict, recordings: dict) -> None:
    """tracking.json: for each tracked recording, the source frames that had no face."""
    from emostudy._io import atomic_write_text

    rows = {}
    for key, (*_, found) in sorted(solved.items()):
        missing = np.flatnonzero(~found).tolist()
        rows[Path(recordings[key]).name] = {"frames": int(len(found)),
                                             "frames_without_face": missing}
    atomic_write_text(folder / "tracking.json", json.dumps(
        {"schema": "emostudy.tracking/1", "recordings": rows}, indent=1) + "\n")


def _stimulus_jobs(needed, solved: dict, recordings: dict, settings: BuildSettings
                   ) -> tuple[list[dict], list[dict]]:
    """One render job and one manifest entry per needed stimulus."""
    jobs, entries = [], []
    for t in needed:
        key = (t.actor, t.emotion)
        apex, n_out, controls, _ = solved[key]
        ext, mime = ("mp4", "video/mp4") if t.kind == "video" else ("png", "image/png")
        rel = f"{t.kind}/{t.stimulus_id}.{ext}"
        job = {"kind": t.kind, "character": t.character, "apex": apex,
               "n_out": n_out, "fps": settings.fps, "size": settings.size,
               "clip_samples": settings.clip_samples, "still_samples": settings.still_samples,
               "recording": str(recordings[key])}
        if t.character != "human":
            job["controls"] = controls[t.method][t.character]
        jobs.append(job)
        entry = {"id": t.stimulus_id, "kind": t.kind, "role": t.role,
                 "character": t.character, "method": t.method, "emotion": t.emotion,
                 "actor": t.actor, "path": rel, "mime": mime}
        if t.kind == "video":
            entry.update(fps=settings.fps, frames=n_out)
        entries.append(entry)
    return jobs, entries
