"""Contact sheets: the characters' key poses, the human actors' apex frames, and the stills
of a built stimulus set (character × method rows)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from emostudy.atomic import atomic_write_bytes
from emostudy.vocabulary import EMOTIONS, HUMAN
from stimuli_gen.characters.assets_io import actor, character
from stimuli_gen.characters.catalog import ACTOR_IDS, CHARACTER_IDS, prototype_weights
from stimuli_gen.render.renderer import Renderer

__all__ = ["character_sheet", "actor_sheet", "stimulus_sheet"]


def _grid(rows: list[tuple[str, list[np.ndarray]]], size: int) -> bytes:
    label_w, label_h = max(90, 9 * max(len(name) for name, _ in rows)), 28
    w, h = label_w + size * len(EMOTIONS), label_h + size * len(rows)
    sheet = Image.new("RGB", (w, h), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    font = ImageFont.load_default(size=16)
    for j, e in enumerate(EMOTIONS):
        draw.text(
            (label_w + j * size + size // 2, label_h // 2),
            e,
            fill=(20, 20, 20),
            anchor="mm",
            font=font,
        )
    for i, (name, imgs) in enumerate(rows):
        draw.text(
            (label_w // 2, label_h + i * size + size // 2),
            name,
            fill=(20, 20, 20),
            anchor="mm",
            font=font,
        )
        for j, img in enumerate(imgs):
            sheet.paste(Image.fromarray(img), (label_w + j * size, label_h + i * size))
    buf = io.BytesIO()
    sheet.save(buf, format="PNG")
    return buf.getvalue()


def character_sheet(out: str | Path, size: int = 256, characters=None) -> Path:
    """Characters (rows: ours, or the given ``Character`` objects) × the seven key poses
    (columns), as PNG."""
    r = Renderer(size)
    rows = []
    for ch in characters or [character(cid) for cid in CHARACTER_IDS]:
        rows.append((ch.id, [ch.render(r, ch.key_poses[e]) for e in EMOTIONS]))
    return atomic_write_bytes(out, _grid(rows, size))


def actor_sheet(out: str | Path, size: int = 256) -> Path:
    """The four human actors × the seven emotions' apex (their FACS prototypes), as PNG."""
    r = Renderer(size)
    rows = []
    for aid in ACTOR_IDS:
        a = actor(aid)
        rows.append(
            (
                f"actor {aid}",
                [
                    r.render(a.pose(prototype_weights(e)), a.mesh.colors, a.mesh.faces)
                    for e in EMOTIONS
                ],
            )
        )
    return atomic_write_bytes(out, _grid(rows, size))


def stimulus_sheet(stimuli: str | Path, out: str | Path, size: int = 160) -> Path:
    """The stills of a built stimulus folder: one row per character × method (the human
    row first), the seven emotions across, as PNG."""
    from emostudy.manifest import load_manifest

    stimuli = Path(stimuli)
    stills = [e for e in load_manifest(stimuli).stimuli if e.kind == "image"]
    by_row: dict[str, dict[str, Path]] = {}
    for e in stills:
        label = HUMAN if e.character == HUMAN else f"{e.character} {e.method}"
        if e.method == "blendshape" and e.actor == "06":
            continue  # the practice trial
        by_row.setdefault(label, {})[e.emotion] = stimuli / e.path
    blank = np.full((size, size, 3), 255, dtype=np.uint8)
    rows = []
    for label, cells in by_row.items():
        rows.append(
            (
                label,
                [
                    np.asarray(
                        Image.open(cells[em])
                        .convert("RGB")
                        .resize((size, size), Image.Resampling.LANCZOS)
                    )
                    if em in cells
                    else blank
                    for em in EMOTIONS
                ],
            )
        )
    return atomic_write_bytes(out, _grid(rows, size))
