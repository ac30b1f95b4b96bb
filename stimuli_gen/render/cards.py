"""Test cards: a manifest-complete stimulus folder without faces, for dry runs of a protocol.

Every stimulus a protocol needs becomes a small abstract picture (and a 24 fps H.264 clip
for video) whose colours come from a hash of its id. They carry no expression: use them to
test the app, the bots and the export, never as a study's stimuli. ``emostudy stimuli build``
makes the real ones.
"""

from __future__ import annotations

import hashlib
import io
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from PIL import Image

from emostudy.atomic import atomic_directory, atomic_write_bytes
from emostudy.manifest import needed_stimuli, write_manifest
from emostudy.protocol import Protocol
from stimuli_gen.render.video import encode_mp4

__all__ = ["build_cards", "card_frames"]

GENERATOR = {"name": "emostudy.stimuli_gen.render.cards", "version": "1", "seed": 0}


def card_frames(stimulus_id: str, size: int, frames: int) -> np.ndarray:
    """``frames`` × size × size × 3 uint8: a hashed colour field with a bar that moves."""
    h = hashlib.sha256(stimulus_id.encode()).digest()
    base = np.frombuffer(h[:3], dtype=np.uint8).astype(np.float64)
    accent = np.frombuffer(h[3:6], dtype=np.uint8).astype(np.float64)
    yy, xx = np.mgrid[0:size, 0:size] / max(size - 1, 1)
    field = base[None, None] * (0.55 + 0.45 * yy[..., None])
    out = np.empty((frames, size, size, 3), dtype=np.uint8)
    for f in range(frames):
        x0 = (f / max(frames, 1) + h[6] / 255) % 1.0
        bar = np.abs(xx - x0) < 0.08
        img = field.copy()
        img[bar] = accent
        out[f] = np.clip(img, 0, 255).astype(np.uint8)
    return out


def build_cards(
    protocol: Protocol,
    out: str | Path,
    size: int = 64,
    frames: int = 24,
    corrupt: Iterable[str] = (),
) -> Path:
    """Write test cards for every stimulus ``protocol`` needs, and ``manifest.json``.

    Ids in ``corrupt`` get a video file of garbage bytes (for playback-error tests); the
    manifest still matches their bytes, as a broken encoder's output would.
    """
    out = Path(out)
    corrupt = set(corrupt)
    with atomic_directory(out) as tmp:
        entries = []
        for t in needed_stimuli(protocol):
            sid = t.stimulus_id
            levels = {
                "id": sid,
                "kind": t.kind,
                "role": t.role,
                "character": t.character,
                "method": t.method,
                "emotion": t.emotion,
                "actor": t.actor,
                "width": size,
                "height": size,
            }
            if t.kind == "image":
                buf = io.BytesIO()
                Image.fromarray(card_frames(sid, size, 1)[0]).save(buf, format="PNG")
                rel = f"image/{sid}.png"
                atomic_write_bytes(tmp / rel, buf.getvalue())
                entries.append({**levels, "path": rel, "mime": "image/png"})
            else:
                rel = f"video/{sid}.mp4"
                (tmp / "video").mkdir(exist_ok=True)
                if sid in corrupt:
                    atomic_write_bytes(tmp / rel, b"\x00\x00\x00\x18ftypmp42" + bytes(2000))
                else:
                    encode_mp4(card_frames(sid, size, frames), tmp / rel)
                entries.append(
                    {**levels, "path": rel, "mime": "video/mp4", "fps": 24.0, "frames": frames}
                )
        write_manifest(tmp, entries, GENERATOR)
    return out
