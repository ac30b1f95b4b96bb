"""A stimulus's animation curves: ``curves/<stimulus id>.csv`` in a built stimulus folder.

One row per output frame (a clip's every frame; a still's one apex frame): ``frame``,
``time_s``, the take's 52 ARKit weights as ``arkit.<name>`` and the character's controller
values as ``rig.<controller>`` (its ``rig.json`` order). Six decimals, so that the same build
gives the same bytes. This is the dataset of the paper's §6.4: what drove every stimulus.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from emostudy.atomic import atomic_write_text
from emostudy.errors import InputError
from stimuli_gen.humans.arkit import ARKIT_52

__all__ = ["Curves", "write_curves", "read_curves", "CurvesError"]


class CurvesError(InputError):
    """A curves CSV that does not read."""


@dataclass
class Curves:
    character: str
    frames: np.ndarray  # output frame numbers
    times: np.ndarray  # seconds
    weights: np.ndarray  # N × 52 ARKit
    controls: np.ndarray  # N × C
    controllers: list[str]


def write_curves(
    path: str | Path,
    frames: np.ndarray,
    fps: float,
    weights: np.ndarray,
    controllers: list[str],
    controls: np.ndarray,
) -> Path:
    """Write the curves of one stimulus (``controllers``: its character's, rig order)."""
    names = controllers
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["frame", "time_s", *(f"arkit.{a}" for a in ARKIT_52), *(f"rig.{c}" for c in names)])
    for f, wt, c in zip(frames, weights, controls, strict=True):
        w.writerow([int(f), f"{f / fps:.6f}", *(f"{v:.6f}" for v in wt), *(f"{v:.6f}" for v in c)])
    return atomic_write_text(path, buf.getvalue())


def read_curves(path: str | Path, character: str) -> Curves:
    """Read and check a curves CSV against ``character``'s rig."""
    from stimuli_gen.characters.assets_io import character as load

    path = Path(path)
    names = load(character).rig.names
    want = ["frame", "time_s", *(f"arkit.{a}" for a in ARKIT_52), *(f"rig.{c}" for c in names)]
    try:
        rows = list(csv.reader(io.StringIO(path.read_text(encoding="utf-8"))))
    except (OSError, UnicodeDecodeError) as exc:
        raise CurvesError(f"{path}: cannot read: {exc}") from None
    if not rows or rows[0] != want:
        got = rows[0] if rows else []
        bad = next(
            (
                f"column {k + 1} is {g!r}, expected {w!r}"
                for k, (g, w) in enumerate(zip(got, want, strict=False))
                if g != w
            ),
            f"{len(got)} columns, expected {len(want)}",
        )
        raise CurvesError(f"{path}: header: {bad} (the curves of {character!r})")
    if len(rows) < 2:
        raise CurvesError(f"{path}: no frames")
    data = np.empty((len(rows) - 1, len(want)))
    for r, row in enumerate(rows[1:], start=2):
        if len(row) != len(want):
            raise CurvesError(f"{path}: row {r}: {len(row)} fields, expected {len(want)}")
        for k, v in enumerate(row):
            try:
                data[r - 2, k] = float(v)
            except ValueError:
                raise CurvesError(f"{path}: row {r}, {want[k]}: {v!r} is not a number") from None
            if not math.isfinite(data[r - 2, k]):
                raise CurvesError(f"{path}: row {r}, {want[k]}: {v!r} is not finite")
    if np.any(np.diff(data[:, 1]) <= 0):
        raise CurvesError(f"{path}: time_s must increase from row to row")
    return Curves(
        character,
        data[:, 0].astype(int),
        data[:, 1],
        data[:, 2 : 2 + 52],
        data[:, 2 + 52 :],
        list(names),
    )
