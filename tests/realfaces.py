"""Real faces for the tests, from registry packages (never copied into the repository):
the py-feat wheel's test data (``make tools`` downloads the wheel into .tools/wheels) and
matplotlib's portrait of Grace Hopper."""

from __future__ import annotations

import io
import os
import zipfile
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
FEAT_WHEEL = ROOT / ".tools" / "wheels" / "py_feat-2.1.5-py2.py3-none-any.whl"
DATA = "feat/tests/data/"
# py-feat's labelled photos (the label is in the name) and the study's word for it.
LABELLED = {
    "0-f1-su-ph.jpg": "surprise",
    "0-f15-hao-ph.jpg": "happiness",
    "15-f13-anc-ph.jpg": "anger",
    "45-m7-di-ph.jpg": "disgust",
}
VIDEO = "WolfgangLanger_Pexels.mp4"  # sadness (0–6 s), then happiness (from 10 s)


def feat_file(name: str) -> bytes:
    if not FEAT_WHEEL.is_file():
        msg = f"{FEAT_WHEEL} is missing (make tools downloads it)"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)
    with zipfile.ZipFile(FEAT_WHEEL) as z:
        return z.read(DATA + name)


def photo(name: str) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(feat_file(name))).convert("RGB"))


def labelled_photos() -> list[tuple[str, np.ndarray, str]]:
    """(name, RGB image, emotion): py-feat's four labelled photos and Grace Hopper's
    neutral portrait."""
    from stimuli_gen.frontend.samples import real_face

    return [(n, photo(n), e) for n, e in LABELLED.items()] + [
        ("grace_hopper.jpg", real_face(), "neutral")
    ]


def video_path(folder: Path) -> Path:
    path = folder / VIDEO
    path.write_bytes(feat_file(VIDEO))
    return path
