"""ARKit-52 blendshape tracks and the readers of the formats users have.

A :class:`BlendshapeTrack` is T frames × the 52 ARKit weights in :data:`ARKIT_52` order, at
a frame rate. Readers accept:

- Live Link Face CSV (Unreal's iPhone app): ``Timecode`` (``HH:MM:SS:FF.fff``),
  ``BlendShapeCount`` or ``BlendshapeCount``, the 52 shapes in PascalCase, then head and eye
  rotations (ignored); any frame rate, resampled to the pipeline's;
- MediaPipe FaceLandmarker output (``ClassificationList`` text proto, camelCase names,
  ``_neutral`` extra, no ``tongueOut`` → 0);
- a plain CSV with one column per ARKit name (camelCase or PascalCase) and optionally
  ``time`` (s), ``timestamp_ms`` or ``frame`` — MediaPipe blendshape CSVs as users export
  them included (``_neutral`` dropped, a missing ``tongueOut`` filled with 0);
- per-frame arrays: a ``.npy`` (T × K) with its names beside it (``X.names.json``, a JSON
  list, or ``X.names.txt``, one per line), or a ``.json`` ``{"names": [...], "weights":
  [[...], ...], "fps": 30}``.

A shape the file lacks that the reader may fill (``tongueOut``, which MediaPipe does not
estimate) becomes 0 and is listed in ``BlendshapeTrack.filled``, for the caller to report.

Every reader raises :class:`BlendshapeFileError` naming the file, row and column.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from emostudy.errors import InputError
from emostudy.userfiles import check_regular_file, read_user_text

__all__ = [
    "ARKIT_52",
    "BlendshapeTrack",
    "BlendshapeFileError",
    "read_livelinkface",
    "read_mediapipe_pbtxt",
    "read_blendshape_csv",
    "read_blendshape_array",
    "read_blendshapes",
    "canonical_name",
    "BLENDSHAPE_SUFFIXES",
    "GAZE",
]

BLENDSHAPE_SUFFIXES = (".csv", ".pbtxt", ".npy", ".json")
_FILLABLE = ("tongueOut",)  # shapes MediaPipe does not estimate: 0 when absent
_IGNORED = {"_neutral"}  # MediaPipe's extra category

# Apple's ARFaceAnchor.BlendShapeLocation names, in the order of its documentation.
# fmt: off
ARKIT_52: tuple[str, ...] = (
    "eyeBlinkLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft",
    "eyeSquintLeft", "eyeWideLeft",
    "eyeBlinkRight", "eyeLookDownRight", "eyeLookInRight", "eyeLookOutRight", "eyeLookUpRight",
    "eyeSquintRight", "eyeWideRight",
    "jawForward", "jawLeft", "jawRight", "jawOpen",
    "mouthClose", "mouthFunnel", "mouthPucker", "mouthLeft", "mouthRight",
    "mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft", "mouthFrownRight", "mouthDimpleLeft",
    "mouthDimpleRight",
    "mouthStretchLeft", "mouthStretchRight", "mouthRollLower", "mouthRollUpper", "mouthShrugLower",
    "mouthShrugUpper",
    "mouthPressLeft", "mouthPressRight", "mouthLowerDownLeft", "mouthLowerDownRight",
    "mouthUpperUpLeft", "mouthUpperUpRight",
    "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight",
    "cheekPuff", "cheekSquintLeft", "cheekSquintRight",
    "noseSneerLeft", "noseSneerRight", "tongueOut",
)
# fmt: on
_INDEX = {n.lower(): i for i, n in enumerate(ARKIT_52)}
# Where the eyes look (eyeLook…, both eyes): not an expression's part.
GAZE: tuple[int, ...] = tuple(i for i, n in enumerate(ARKIT_52) if n.startswith("eyeLook"))
_TIMECODE = re.compile(r"^(\d{1,2}):(\d{2}):(\d{2})[:;.](\d{1,3}(?:\.\d+)?)$")
_TIMECODE_RATES = (24, 25, 30, 48, 50, 60, 120)
_LLF_EXTRA = {"headyaw", "headpitch", "headroll"} | {
    f"{eye}eye{turn}" for eye in ("left", "right") for turn in ("yaw", "pitch", "roll")
}
_TOLERANCE = 1e-6  # trackers print 1.0000001 for 1


class BlendshapeFileError(InputError):
    """A blendshape file that cannot be read, with the file, row and column at fault."""


def canonical_name(name: str) -> str | None:
    """The ARKit name for any capitalisation (``MouthSmileLeft`` → ``mouthSmileLeft``)."""
    i = _INDEX.get(name.strip().lower())
    return None if i is None else ARKIT_52[i]


@dataclass(frozen=True)
class BlendshapeTrack:
    """T × 52 ARKit weights in [0, 1] at ``fps`` frames per second."""

    weights: np.ndarray
    fps: float
    source: str = ""
    filled: tuple[str, ...] = ()  # shapes the file lacked, set to 0

    def __post_init__(self) -> None:
        w = np.asarray(self.weights, dtype=np.float64)
        if w.ndim != 2 or w.shape[1] != len(ARKIT_52):
            raise ValueError(f"weights must be T x 52, got {w.shape}")
        object.__setattr__(self, "weights", w)

    @property
    def n_frames(self) -> int:
        return self.weights.shape[0]

    @property
    def duration(self) -> float:
        return self.n_frames / self.fps

    def column(self, name: str) -> np.ndarray:
        return self.weights[:, ARKIT_52.index(name)]

    def resample(self, fps: float) -> BlendshapeTrack:
        """Linear interpolation onto a regular grid at ``fps`` over the same duration."""
        times = np.arange(self.n_frames) / self.fps
        track = _on_grid(times, self.weights, fps, self.source)
        return BlendshapeTrack(track.weights, fps, self.source, self.filled)


def _on_grid(times: np.ndarray, weights: np.ndarray, fps: float, source: str) -> BlendshapeTrack:
    t = times - times[0]
    n = max(1, int(math.floor(t[-1] * fps + 1e-9)) + 1)
    grid = np.arange(n) / fps
    out = np.empty((n, weights.shape[1]))
    for j in range(weights.shape[1]):
        out[:, j] = np.interp(grid, t, weights[:, j])
    return BlendshapeTrack(out, fps, source)


def _check_values(
    values: np.ndarray, names: list[str], source: str, first_row: int = 2
) -> np.ndarray:
    bad = ~np.isfinite(values)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise BlendshapeFileError(
            f"{source}:row {r + first_row}: column '{names[c]}': is not a number"
        )
    out_of = (values < -_TOLERANCE) | (values > 1 + _TOLERANCE)
    if out_of.any():
        r, c = np.argwhere(out_of)[0]
        raise BlendshapeFileError(
            f"{source}:row {r + first_row}: column '{names[c]}': {values[r, c]:g} is outside [0, 1]"
        )
    return np.clip(values, 0.0, 1.0)


# A blendshape file's budget: an hour of 52 weights at 60 fps is about 40 MB as CSV.
MAX_TRACK_BYTES = 256 * 1024 * 1024


def _checked(path: Path) -> Path:
    check_regular_file(path, str(path), MAX_TRACK_BYTES, BlendshapeFileError)
    return path


def _read_rows(path: Path) -> tuple[list[str], list[list[str]]]:
    _checked(path)
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.reader(fh))
    except FileNotFoundError:
        raise BlendshapeFileError(f"{path}: no such file") from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise BlendshapeFileError(f"{path}: not a readable CSV: {exc}") from None
    rows = [r for r in rows if any(cell.strip() for cell in r)]
    if len(rows) < 2:
        raise BlendshapeFileError(f"{path}: no data rows")
    return [h.strip() for h in rows[0]], rows[1:]


def _matrix(
    path: Path,
    header: list[str],
    rows: list[list[str]],
    columns: dict[str, int],
) -> np.ndarray:
    """Rows × 52 floats from the named ``columns`` (ARKit name → column index)."""
    out = np.zeros((len(rows), len(ARKIT_52)))
    for r, row in enumerate(rows):
        if len(row) != len(header):
            raise BlendshapeFileError(
                f"{path}:row {r + 2}: has {len(row)} fields, the header has {len(header)}"
            )
        for name, c in columns.items():
            try:
                out[r, ARKIT_52.index(name)] = float(row[c])
            except ValueError:
                raise BlendshapeFileError(
                    f"{path}:row {r + 2}: column '{header[c]}': {row[c]!r} is not a number"
                ) from None
    names = [header[columns[n]] if n in columns else n for n in ARKIT_52]
    return _check_values(out, names, str(path))


def _shape_columns(path: Path, header: list[str], skip: set[str]) -> dict[str, int]:
    """ARKit name → column; ``_neutral`` and the ``skip`` columns are passed over, a
    missing fillable shape is allowed (the caller fills it)."""
    columns: dict[str, int] = {}
    unknown = []
    for c, h in enumerate(header):
        if h.lower() in skip or h in _IGNORED:
            continue
        name = canonical_name(h)
        if name is None:
            unknown.append(h)
        elif name in columns:
            raise BlendshapeFileError(f"{path}: column '{h}' appears twice")
        else:
            columns[name] = c
    if unknown:
        raise BlendshapeFileError(
            f"{path}: unknown column(s) {unknown[:5]}; expected the 52 "
            "ARKit blendshape names (e.g. mouthSmileLeft)"
        )
    missing = [n for n in ARKIT_52 if n not in columns and n not in _FILLABLE]
    if missing:
        raise BlendshapeFileError(
            f"{path}: missing column(s) {missing[:5]}"
            f"{' …' if len(missing) > 5 else ''} "
            f"({len(missing)} of the 52 ARKit names)"
        )
    return columns


def _filled(columns) -> tuple[str, ...]:
    return tuple(n for n in _FILLABLE if n not in columns)


def _timecode_seconds(path: Path, values: list[str], rate: float | None) -> np.ndarray:
    parts = []
    for r, v in enumerate(values):
        m = _TIMECODE.match(v.strip())
        if not m:
            raise BlendshapeFileError(
                f"{path}:row {r + 2}: column 'Timecode': {v!r} is not HH:MM:SS:FF.fff"
            )
        parts.append([float(g) for g in m.groups()])
    tc = np.array(parts)
    if rate is None:
        # The frame field counts at the timecode's rate: the smallest standard rate above
        # the largest frame number seen.
        top = tc[:, 3].max()
        rate = next((r for r in _TIMECODE_RATES if top < r), None)
        if rate is None:
            raise BlendshapeFileError(
                f"{path}: column 'Timecode': frame numbers up to {top:g} "
                "fit no standard rate; pass the timecode rate"
            )
    secs = tc[:, 0] * 3600 + tc[:, 1] * 60 + tc[:, 2] + tc[:, 3] / rate
    if np.any(np.diff(secs) <= 0):
        r = int(np.flatnonzero(np.diff(secs) <= 0)[0]) + 3
        raise BlendshapeFileError(f"{path}:row {r}: column 'Timecode': time does not increase")
    return secs


def read_livelinkface(
    path: str | Path, fps: float = 30.0, timecode_rate: float | None = None
) -> BlendshapeTrack:
    """A Live Link Face CSV, resampled to ``fps``.

    >>> track = read_livelinkface("../shared/fixtures/livelinkface/"
    ...                           "MySlate_3_Jason_Millers_iPhone.csv")
    >>> track.fps, track.weights.shape
    (30.0, (164, 52))
    """
    path = Path(path)
    header, rows = _read_rows(path)
    lower = [h.lower() for h in header]
    if "timecode" not in lower or "blendshapecount" not in lower:
        raise BlendshapeFileError(
            f"{path}: not a Live Link Face CSV (needs 'Timecode' and 'BlendShapeCount' columns)"
        )
    columns = _shape_columns(path, header, {"timecode", "blendshapecount"} | _LLF_EXTRA)
    weights = _matrix(path, header, rows, columns)
    secs = _timecode_seconds(path, [r[lower.index("timecode")] for r in rows], timecode_rate)
    if len(rows) == 1:
        return BlendshapeTrack(weights, fps, str(path))
    return _on_grid(secs, weights, fps, str(path))


def read_blendshape_csv(path: str | Path, fps: float = 30.0) -> BlendshapeTrack:
    """A plain CSV of the 52 names; ``time`` (seconds) resamples, else rows are frames at
    ``fps`` (a ``frame`` column, if any, must count up from its first value)."""
    path = Path(path)
    header, rows = _read_rows(path)
    lower = [h.lower() for h in header]
    columns = _shape_columns(path, header, {"time", "timestamp_ms", "frame"})
    weights = _matrix(path, header, rows, columns)
    filled = _filled(columns)
    for name, scale in (("time", 1.0), ("timestamp_ms", 1e-3)):
        if name not in lower:
            continue
        c = lower.index(name)
        try:
            secs = np.array([float(r[c]) for r in rows]) * scale
        except ValueError:
            raise BlendshapeFileError(
                f"{path}: column '{header[c]}' must be "
                f"{'seconds' if scale == 1 else 'milliseconds'}"
            ) from None
        if len(rows) > 1 and np.any(np.diff(secs) <= 0):
            r = int(np.flatnonzero(np.diff(secs) <= 0)[0]) + 3
            raise BlendshapeFileError(f"{path}:row {r}: column '{header[c]}' does not increase")
        track = (
            _on_grid(secs, weights, fps, str(path))
            if len(rows) > 1
            else BlendshapeTrack(weights, fps, str(path))
        )
        return BlendshapeTrack(track.weights, fps, str(path), filled)
    if "frame" in lower:
        c = lower.index("frame")
        frames = [r[c].strip() for r in rows]
        expected = (
            [str(int(frames[0]) + i) for i in range(len(frames))] if frames[0].isdigit() else []
        )
        if frames != expected:
            raise BlendshapeFileError(f"{path}: column 'frame' must count up by one")
    return BlendshapeTrack(weights, fps, str(path), filled)


_PB_ENTRY = re.compile(r"classification\s*\{(.*?)\}", re.S)
_PB_FIELD = re.compile(r"(\w+)\s*:\s*(\"[^\"]*\"|[-+0-9.eE]+)")


def read_mediapipe_pbtxt(path: str | Path, fps: float = 30.0) -> BlendshapeTrack:
    """One frame of MediaPipe FaceLandmarker blendshapes (a ClassificationList text proto).

    ``_neutral`` is dropped; MediaPipe has no ``tongueOut``, which becomes 0.
    """
    path = Path(path)
    text = read_user_text(path, str(path), MAX_TRACK_BYTES, BlendshapeFileError)
    entries = _PB_ENTRY.findall(text)
    if not entries:
        raise BlendshapeFileError(f"{path}: no 'classification {{ ... }}' entries")
    weights = np.zeros((1, len(ARKIT_52)))
    seen = set()
    for k, body in enumerate(entries):
        fields = {m.group(1): m.group(2).strip('"') for m in _PB_FIELD.finditer(body)}
        label = fields.get("label") or fields.get("category_name")
        if label is None or "score" not in fields:
            raise BlendshapeFileError(f"{path}: entry {k + 1}: needs 'label' and 'score'")
        if label == "_neutral":
            continue
        name = canonical_name(label)
        if name is None:
            raise BlendshapeFileError(f"{path}: entry {k + 1}: unknown label {label!r}")
        weights[0, ARKIT_52.index(name)] = float(fields["score"])
        seen.add(name)
    missing = [n for n in ARKIT_52 if n not in seen and n != "tongueOut"]
    if missing:
        raise BlendshapeFileError(f"{path}: missing label(s) {missing[:5]}")
    _check_values(weights, list(ARKIT_52), str(path), first_row=1)
    return BlendshapeTrack(weights, fps, str(path), tuple(n for n in _FILLABLE if n not in seen))


def _array_names(path: Path) -> tuple[list[str], Path]:
    """The names file of a ``.npy``: ``X.names.json`` (a list) or ``X.names.txt``."""
    import json

    for names_path in (path.with_suffix(".names.json"), path.with_suffix(".names.txt")):
        if not names_path.is_file():
            continue
        text = _checked(names_path).read_text(encoding="utf-8")
        if names_path.suffix == ".json":
            try:
                names = json.loads(text)
            except ValueError as exc:
                raise BlendshapeFileError(f"{names_path}: not JSON: {exc}") from None
            if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
                raise BlendshapeFileError(f"{names_path}: must be a JSON list of names")
        else:
            names = [line.strip() for line in text.splitlines() if line.strip()]
        return names, names_path
    raise BlendshapeFileError(
        f"{path}: no names file beside it ({path.stem}.names.json or "
        f"{path.stem}.names.txt, the shape of each column)"
    )


def read_blendshape_array(path: str | Path, fps: float = 30.0) -> BlendshapeTrack:
    """Per-frame weights as an array: a ``.npy`` (T × K) with its names file, or a ``.json``
    ``{"names": [...], "weights": [[...], ...], "fps": 30}`` (``fps`` optional)."""
    import json

    path = _checked(Path(path))
    if path.suffix.lower() == ".npy":
        names, names_path = _array_names(path)
        try:
            values = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as exc:
            raise BlendshapeFileError(f"{path}: not a .npy array: {exc}") from None
        where = f"{path} (names: {names_path.name})"
    else:
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (ValueError, UnicodeDecodeError) as exc:
            raise BlendshapeFileError(f"{path}: not JSON: {exc}") from None
        if not isinstance(doc, dict) or "names" not in doc or "weights" not in doc:
            raise BlendshapeFileError(
                f'{path}: expected {{"names": [...], "weights": [[...], ...]}}'
            )
        names, rows = doc["names"], doc["weights"]
        if not isinstance(names, list) or not isinstance(rows, list):
            raise BlendshapeFileError(f"{path}: 'names' and 'weights' must be lists")
        for r, row in enumerate(rows):
            if not isinstance(row, list) or len(row) != len(names):
                raise BlendshapeFileError(
                    f"{path}: weights row {r}: needs {len(names)} numbers, one per name"
                )
        try:
            values = np.array(rows, dtype=float)
        except (TypeError, ValueError):
            raise BlendshapeFileError(f"{path}: weights must be numbers") from None
        fps = float(doc.get("fps", fps))
        where = str(path)
    if values.ndim != 2 or values.shape[1] != len(names) or not len(values):
        raise BlendshapeFileError(
            f"{where}: expected frames × {len(names)} values (one "
            f"column per name), got shape {values.shape}"
        )
    columns = _shape_columns(path, [str(n) for n in names], set())
    weights = np.zeros((len(values), len(ARKIT_52)))
    for name, c in columns.items():
        weights[:, ARKIT_52.index(name)] = values[:, c]
    weights = _check_values(weights, list(ARKIT_52), where, first_row=0)
    return BlendshapeTrack(weights, fps, str(path), _filled(columns))


def read_blendshapes(path: str | Path, fps: float = 30.0) -> BlendshapeTrack:
    """Any of the above, told apart by extension and header."""
    path = Path(path)
    if path.suffix.lower() in (".pbtxt", ".txt"):
        return read_mediapipe_pbtxt(path, fps)
    if path.suffix.lower() in (".npy", ".json"):
        return read_blendshape_array(path, fps)
    header, _ = _read_rows(path)
    if "timecode" in [h.lower() for h in header]:
        return read_livelinkface(path, fps)
    return read_blendshape_csv(path, fps)
