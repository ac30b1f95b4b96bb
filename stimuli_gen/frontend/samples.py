"""A real face to try the tracker on, without downloading anything.

matplotlib ships the official US Navy portrait of Grace Hopper (public domain) in its
sample data; :func:`real_face_clip` moves a virtual camera over it (zoom, pan, a few
degrees of roll), which gives a short video of a real face moving in the frame (not a
real performance: the expression does not change).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["real_face", "real_face_clip"]


def real_face() -> np.ndarray:
    """Grace Hopper's portrait, 600 × 512 × 3 uint8 RGB."""
    import matplotlib
    from PIL import Image

    path = Path(matplotlib.get_data_path()) / "sample_data" / "grace_hopper.jpg"
    return np.asarray(Image.open(path).convert("RGB"))


def real_face_clip(n: int, image: np.ndarray | None = None) -> np.ndarray:
    """n frames of ``image`` (default :func:`real_face`) seen by a camera that zooms in
    10 %, pans and rolls up to 4°."""
    from stimuli_gen.frontend.tracker import warp

    image = real_face() if image is None else image
    h, w = image.shape[:2]
    frames = []
    for k in range(n):
        t = k / max(n - 1, 1)
        s, a = 1.0 - 0.1 * t, np.radians(4 * np.sin(np.pi * t))
        rot = s * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        centre = np.array([w / 2 + 12 * t, h / 2 - 8 * t])
        m = np.c_[rot, centre - rot @ np.array([w / 2, h / 2])]
        frames.append(warp(image, m, max(h, w))[:h, :w])
    return np.stack(frames)
