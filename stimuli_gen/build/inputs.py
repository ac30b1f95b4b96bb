"""What the build reads: the recordings of a RAVDESS-layout folder, as takes.

- :func:`find_recordings`: the recording of each (actor, emotion) take a protocol needs;
- :func:`read_take`: a generated (or lab) recording: video, Live Link Face CSV and
  68-point landmarks;
- :func:`tracked_input`: a real face from ``--input``: a video tracked, a photo tracked once
  and held, a Live Link Face CSV alone rendered on the take's actor (docs/frontend.md);
- :func:`input_frames`: the frames a human stimulus is cut from.

A recording that cannot be read is a :class:`RecordingError` naming the file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from emostudy.cache import per_process
from emostudy.errors import InputError
from emostudy.userfiles import check_regular_file
from stimuli_gen.humans.arkit import read_blendshapes, read_livelinkface
from stimuli_gen.humans.ravdess import ravdess_name, scan_ravdess
from stimuli_gen.methods.base import Take

__all__ = [
    "RecordingError",
    "INPUT_KINDS",
    "STILL_SECONDS",
    "find_recordings",
    "read_take",
    "input_frames",
    "tracked_input",
]


class RecordingError(InputError):
    """A recording of the performances folder that cannot be read (names the file)."""


# What ``--input`` reads, best first when a take has several: a video is tracked, a photo
# is tracked once and held, a Live Link Face CSV alone is rendered on the take's actor.
INPUT_KINDS = {
    ".mp4": "video",
    ".mov": "video",
    ".mkv": "video",
    ".webm": "video",
    ".avi": "video",
    ".png": "photo",
    ".jpg": "photo",
    ".jpeg": "photo",
    ".csv": "blendshapes",
    ".npy": "blendshapes",
    ".json": "blendshapes",
}
STILL_SECONDS = 3.5  # how long a photo or a CSV-less still is held


def find_recordings(
    folder: Path, takes: set[tuple[str, str]], extensions: tuple[str, ...] = (".mp4",)
) -> dict[tuple[str, str], Path]:
    """The normal-intensity, statement-2, first-repetition recording of each (actor,
    emotion); with several ``extensions``, the first in that order."""
    rank = {e: k for k, e in enumerate(extensions)}
    found: dict[tuple[str, str], Path] = {}
    for r in scan_ravdess(
        folder,
        modality="video",
        intensity="normal",
        statement=2,
        repetition=1,
        extensions=extensions,
    ):
        key = (r.actor, r.emotion)
        assert r.path is not None  # scan_ravdess names files
        if key not in found or rank[r.path.suffix.lower()] < rank[found[key].suffix.lower()]:
            found[key] = r.path
    missing = sorted(takes - set(found))
    if missing:
        names = [
            ravdess_name("video", "speech", e, "normal", 2, 1, a) + extensions[0]
            for a, e in missing[:5]
        ]
        raise FileNotFoundError(
            f"{folder}: no recording for {len(missing)} take(s) the protocol "
            f"needs, e.g. {', '.join(names)}"
        )
    return {k: found[k] for k in takes}


def read_take(mp4: Path) -> Take:
    """A recording of a RAVDESS-layout folder as a ``Take``.

    Beside ``X.mp4`` it needs ``X.csv`` (Live Link Face) and ``X.landmarks.csv``, a row per
    video frame. The video is decoded only when the take's face inputs are asked for, and
    only those frames; they are the video's own frames (no rate conversion).
    """
    from stimuli_gen.render.video import video_info

    csv, lm_csv = mp4.with_suffix(".csv"), mp4.with_name(mp4.stem + ".landmarks.csv")
    for f in (csv, lm_csv):
        if not f.is_file():
            raise FileNotFoundError(
                f"{f}: missing beside {mp4.name} (each recording needs its "
                "Live Link Face CSV and its landmarks CSV)"
            )
    try:
        n_video, video_fps = video_info(mp4)
    except ValueError as exc:
        raise RecordingError(str(exc)) from None
    track = read_livelinkface(csv, fps=video_fps)
    try:
        rows = np.loadtxt(lm_csv, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as exc:
        raise RecordingError(
            f"{lm_csv}: not a landmarks CSV (frame, x0, y0, … x67, y67): {exc}"
        ) from None
    if rows.shape[1] != 1 + 136:
        raise RecordingError(
            f"{lm_csv}: expected frame + 68 x/y pairs per row, got {rows.shape[1]} columns"
        )
    if not np.isfinite(rows).all():
        bad = int(np.argwhere(~np.isfinite(rows))[0][0]) + 2
        raise RecordingError(f"{lm_csv}:row {bad}: a landmark is NaN or infinite")
    n = min(n_video, track.n_frames, len(rows))
    landmarks = rows[:n, 1:].reshape(n, 68, 2)
    return Take(
        track.weights[:n],
        landmarks,
        lambda idx: _video_faces(mp4, landmarks, idx),
        video_fps,
        mp4.stem,
    )


def _video_faces(mp4: Path, landmarks: np.ndarray, idx) -> np.ndarray:
    """The face inputs of frames ``idx`` of a recording, decoding just those frames."""
    from stimuli_gen.render.snapshots import face_inputs
    from stimuli_gen.render.video import read_frames_at

    idx = np.asarray(idx, dtype=int)
    try:
        frames = read_frames_at(mp4, idx)
    except ValueError as exc:
        raise RecordingError(str(exc)) from None
    return face_inputs(frames, landmarks[idx], np.arange(len(idx)))


# An input's budget: a video of a few minutes, a photo a phone takes (it is held as 105
# frames: a 12 MP photo takes 3.8 GB).
MAX_INPUT_BYTES = 2 * 1024**3
MAX_PHOTO_PIXELS = 16 * 10**6


def input_frames(path: Path) -> tuple[np.ndarray, float]:
    """(frames, fps) of an input recording: a video decoded, a photo held for
    ``STILL_SECONDS`` at 30 fps, a Live Link Face CSV rendered on the take's actor. An odd
    width or height loses its last column or row (H.264 in yuv420p needs even sizes)."""
    from stimuli_gen.render.video import read_frames

    check_regular_file(path, str(path), MAX_INPUT_BYTES, RecordingError)
    kind = INPUT_KINDS.get(path.suffix.lower(), "video")
    if kind == "video":
        frames, fps = read_frames(path)
    elif kind == "photo":
        from PIL import Image

        try:
            opened = Image.open(path)
            if opened.size[0] * opened.size[1] > MAX_PHOTO_PIXELS:
                raise RecordingError(
                    f"{path}: {opened.size[0]} x {opened.size[1]} pixels, more than a photo "
                    f"may have ({MAX_PHOTO_PIXELS // 10**6} M): resize it"
                )
            img = np.asarray(opened.convert("RGB"))
        except (OSError, Image.DecompressionBombError) as exc:
            raise RecordingError(f"{path}: not an image: {exc}") from None
        frames, fps = np.repeat(img[None], round(STILL_SECONDS * 30), axis=0), 30.0
    else:
        frames, fps = rendered_csv(path)[0], 30.0
    h, w = frames.shape[1:3]
    return frames[:, : h - h % 2, : w - w % 2], fps


def rendered_csv(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(frames, 68 landmarks, weights) of a Live Link Face CSV on its take's actor (an
    authored actor 01–04, else a generated identity), at 30 fps and 512²."""
    from stimuli_gen.humans.performance import Performance
    from stimuli_gen.humans.ravdess import parse_ravdess_name
    from stimuli_gen.humans.recordings import render_performance
    from stimuli_gen.render.renderer import shared_renderer

    def render() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        name = parse_ravdess_name(path)
        track = read_blendshapes(path, fps=30.0)
        perf = Performance(
            name.actor,
            name.emotion,
            "normal",
            1,
            track.weights,
            np.zeros((track.n_frames, 3)),
            0,
            30.0,
        )
        frames, marks = render_performance(perf, shared_renderer(512, 4))
        return frames, marks, track.weights

    # One take kept at a time: its frames are big.
    return per_process(("rendered-csv", path), render, slot="rendered-csv")


def tracked_input(path: Path):
    """A ``--input`` recording as a take: a video through the face tracker, a photo tracked
    once and held, a CSV rendered on its actor (docs/frontend.md). Returns (take, found)."""
    from stimuli_gen.frontend.blendshapes import FaceBlendshapes
    from stimuli_gen.frontend.takes import tracked_take
    from stimuli_gen.frontend.tracker import FaceTracker
    from stimuli_gen.render.snapshots import face_inputs

    kind = INPUT_KINDS.get(path.suffix.lower(), "video")
    if kind == "blendshapes":
        frames, marks, weights = rendered_csv(path)
        take = Take(weights, marks, lambda idx: face_inputs(frames, marks, idx), 30.0, path.stem)
        return take, np.ones(len(weights), dtype=bool)
    tracker = per_process("face-tracker", FaceTracker)
    blendshapes = per_process("face-blendshapes", FaceBlendshapes)
    frames, fps = input_frames(path)
    try:
        if kind == "photo":
            one, found = tracked_take(frames[:1], fps, path.stem, tracker, blendshapes)
            n = len(frames)
            take = Take(
                np.repeat(one.weights, n, 0),
                np.repeat(one.landmarks, n, 0),
                lambda idx: one.inputs(np.zeros(len(idx), dtype=int)),
                fps,
                path.stem,
                tracked=True,
            )
            return take, np.repeat(found, n)
        return tracked_take(frames, fps, path.stem, tracker, blendshapes)
    except ValueError as exc:
        raise RecordingError(f"{path}: {exc}") from None
