"""From real video to a take: the tracker over every frame, the blendshape network's
weights, and the dropped-face policy.

:func:`track_frames` runs the tracker over a video with the dropped-face policy: a frame
without a face holds the last weights for ``hold_s`` seconds, then they fall linearly to
neutral over ``fade_s``; ``Tracked.found`` records which frames had a face.
:func:`tracked_take` makes a :class:`stimuli_gen.methods.Take` of it, registered to the
mean frontal face.

>>> import numpy as np
>>> from matplotlib import cbook
>>> from PIL import Image
>>> with cbook.get_sample_data("grace_hopper.jpg") as f:       # a real face, 3 frames
...     frames = [np.asarray(Image.open(f).convert("RGB"))] * 3
>>> tracked = track_frames(frames, fps=30.0)
>>> tracked.weights.shape, tracked.landmarks.shape, tracked.found.tolist()
((3, 52), (3, 68, 2), [True, True, True])
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from emostudy.progress import Progress, track
from stimuli_gen.frontend.blendshapes import FaceBlendshapes
from stimuli_gen.frontend.registration import study_points
from stimuli_gen.frontend.tracker import FaceTracker, eye_centres, to68

__all__ = ["Tracked", "track_frames", "tracked_take", "kept", "HOLD_S", "FADE_S"]

HOLD_S, FADE_S = 0.5, 0.25  # the dropped-face policy: hold, then fade to neutral


@dataclass
class Tracked:
    weights: np.ndarray  # T × 52
    landmarks: np.ndarray  # T × 68 × 2 (held like the weights where no face was found)
    found: np.ndarray  # T, bool: a face was tracked in this frame
    fps: float
    eyes: np.ndarray  # T × 2 × 2: the iris centres (tracker.eye_centres), held likewise


def track_frames(
    frames,
    fps: float,
    tracker: FaceTracker | None = None,
    blendshapes: FaceBlendshapes | None = None,
    hold_s: float = HOLD_S,
    fade_s: float = FADE_S,
    progress: Progress | None = None,
) -> Tracked:
    """Track each frame (an iterable of H × W × 3 uint8) and estimate its weights."""
    tracker = tracker or FaceTracker()
    blendshapes = blendshapes or FaceBlendshapes()
    faces = []
    face = None
    for frame in track(frames, progress, "tracking"):
        face = tracker.step(np.asarray(frame), face)
        faces.append(face)
    found = np.array([f is not None for f in faces])
    if not found.any():
        raise ValueError("no face found in any frame")
    est = iter(blendshapes(np.stack([f.points for f in faces if f is not None])))
    weights = [next(est) if f is not None else None for f in faces]
    # The 68 points and the two iris centres are held together where a face is lost.
    marks = [
        np.vstack([to68(f.points), eye_centres(f.points)]) if f is not None else None for f in faces
    ]
    w, m = _fill_gaps(weights, marks, fps, hold_s, fade_s)
    return Tracked(w, m[:, :68], found, fps, m[:, 68:])


def _fill_gaps(weights: list, marks: list, fps: float, hold_s: float, fade_s: float):
    """The dropped-face policy: hold the last face, then fade its weights to neutral (the
    landmarks stay where the face was last seen). Frames before the first face take the
    first face's landmarks and neutral weights."""
    first = next(k for k, w in enumerate(weights) if w is not None)
    w_out, m_out = [], []
    last_w, last_m, since = np.zeros(52), marks[first], 0
    for w, m in zip(weights, marks, strict=True):
        if w is not None:
            last_w, last_m, since = w, m, 0
            w_out.append(w)
            m_out.append(m)
            continue
        since += 1
        w_out.append(last_w * kept(since / fps, hold_s, fade_s))
        m_out.append(last_m)
    return np.stack(w_out), np.stack(m_out)


def kept(seconds_without_face: float, hold_s: float = HOLD_S, fade_s: float = FADE_S) -> float:
    """How much of the last face is kept that long after it was lost: all of it for
    ``hold_s``, then linearly less, none after ``hold_s + fade_s``."""
    t = seconds_without_face - hold_s
    if t <= 0:
        return 1.0
    return max(0.0, 1.0 - t / fade_s) if fade_s > 0 else 0.0


def tracked_take(
    frames: np.ndarray,
    fps: float,
    name: str = "",
    tracker: FaceTracker | None = None,
    blendshapes: FaceBlendshapes | None = None,
    progress: Progress | None = None,
):
    """A :class:`stimuli_gen.methods.Take` from video frames of a real face: weights from
    the blendshape network, landmarks registered to the mean frontal face, the face inputs of the
    human-face classifier.
    Returns (take, found per frame)."""
    from stimuli_gen.methods.base import Take
    from stimuli_gen.render.snapshots import face_inputs

    tracked = track_frames(frames, fps, tracker, blendshapes, progress=progress)
    landmarks = np.stack([study_points(p) for p in tracked.landmarks])

    def inputs(idx) -> np.ndarray:
        # Only the frames asked for (Interpolation's keyframes) are cropped, each framed by
        # its own landmarks in the video's pixels.
        return face_inputs(frames, tracked.landmarks, idx, tracked.eyes)

    return Take(tracked.weights, landmarks, inputs, fps, name, tracked=True), tracked.found
