"""RAVDESS file names and a folder scanner (Livingstone & Russo 2018, PLoS ONE 13(5)).

A RAVDESS name is seven two-digit fields, ``MM-VV-EE-II-SS-RR-AA.ext``: modality (01 full AV,
02 video only, 03 audio only), vocal channel (01 speech, 02 song), emotion (01 neutral,
02 calm, 03 happy, 04 sad, 05 angry, 06 fearful, 07 disgust, 08 surprised), intensity
(01 normal, 02 strong; neutral has no strong), statement (01 "Kids are talking by the door",
02 "Dogs are sitting by the door"), repetition (01, 02), actor (01–24 in RAVDESS; odd male,
even female). A lab's own folder in this layout may go on past 24: any actor 01–99 is read.
The paper used video-only, normal-intensity recordings of statement 2 by two male and two
female actors.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from emostudy.errors import InputError

__all__ = [
    "RavdessName",
    "RavdessNameError",
    "parse_ravdess_name",
    "ravdess_name",
    "scan_ravdess",
    "EMOTION_CODES",
    "PAPER_SELECTION",
]

MODALITIES = {"01": "audio-video", "02": "video", "03": "audio"}
CHANNELS = {"01": "speech", "02": "song"}
# RAVDESS codes → our emotion names; calm (02) has no counterpart in the study's seven.
EMOTION_CODES = {
    "01": "neutral",
    "02": "calm",
    "03": "happiness",
    "04": "sadness",
    "05": "anger",
    "06": "fear",
    "07": "disgust",
    "08": "surprise",
}
INTENSITIES = {"01": "normal", "02": "strong"}
STATEMENTS = {"01": "Kids are talking by the door", "02": "Dogs are sitting by the door"}
PAPER_SELECTION = {"modality": "video", "channel": "speech", "intensity": "normal", "statement": 2}

_NAME = re.compile(r"^(\d\d)-(\d\d)-(\d\d)-(\d\d)-(\d\d)-(\d\d)-(\d\d)$")


class RavdessNameError(InputError):
    """A file name that is not a RAVDESS name."""


@dataclass(frozen=True)
class RavdessName:
    modality: str  # audio-video | video | audio
    channel: str  # speech | song
    emotion: str  # neutral | calm | happiness | sadness | anger | fear | disgust | surprise
    intensity: str  # normal | strong
    statement: int  # 1 | 2
    repetition: int  # 1 | 2
    actor: str  # "01".."99" (RAVDESS: 01..24)
    path: Path | None = None

    @property
    def sex(self) -> str:
        return "male" if int(self.actor) % 2 else "female"

    @property
    def stem(self) -> str:
        return ravdess_name(
            self.modality,
            self.channel,
            self.emotion,
            self.intensity,
            self.statement,
            self.repetition,
            self.actor,
        )


def _code(table: dict[str, str], value: str, what: str) -> str:
    for code, name in table.items():
        if name == value:
            return code
    raise ValueError(f"unknown {what} {value!r}; one of {list(table.values())}")


def ravdess_name(
    modality: str,
    channel: str,
    emotion: str,
    intensity: str,
    statement: int,
    repetition: int,
    actor: str,
) -> str:
    """The file stem for these levels (``ravdess_name("video", "speech", "anger", "normal",
    2, 1, "03")`` → ``02-01-05-01-02-01-03``)."""
    if not (str(actor).isascii() and str(actor).isdigit() and 1 <= int(actor) <= 99):
        raise RavdessNameError(f"actor {actor!r} is not 01..99")
    if emotion == "neutral" and intensity == "strong":
        raise ValueError("RAVDESS has no strong-intensity neutral")
    return "-".join(
        [
            _code(MODALITIES, modality, "modality"),
            _code(CHANNELS, channel, "channel"),
            _code(EMOTION_CODES, emotion, "emotion"),
            _code(INTENSITIES, intensity, "intensity"),
            f"{int(statement):02d}",
            f"{int(repetition):02d}",
            f"{int(actor):02d}",
        ]
    )


def parse_ravdess_name(name: str | Path) -> RavdessName:
    """Parse a RAVDESS file name (any extension)."""
    path = Path(name)
    m = _NAME.match(path.stem)
    if not m:
        raise RavdessNameError(f"{path.name}: not a RAVDESS name (MM-VV-EE-II-SS-RR-AA)")
    mm, vv, ee, ii, ss, rr, aa = m.groups()
    checks = [
        (mm, MODALITIES, "modality"),
        (vv, CHANNELS, "vocal channel"),
        (ee, EMOTION_CODES, "emotion"),
        (ii, INTENSITIES, "intensity"),
        (ss, STATEMENTS, "statement"),
        (rr, {"01": "", "02": ""}, "repetition"),
    ]
    for code, table, what in checks:
        if code not in table:
            raise RavdessNameError(f"{path.name}: {what} code {code} is not one of {sorted(table)}")
    if aa == "00":
        raise RavdessNameError(f"{path.name}: actor 00 is not 01..99")
    if ee == "01" and ii == "02":
        raise RavdessNameError(f"{path.name}: RAVDESS has no strong-intensity neutral")
    if vv == "02" and ee in ("07", "08"):
        raise RavdessNameError(f"{path.name}: RAVDESS song has no disgust or surprise")
    return RavdessName(
        MODALITIES[mm],
        CHANNELS[vv],
        EMOTION_CODES[ee],
        INTENSITIES[ii],
        int(ss),
        int(rr),
        aa,
        path if path.parent != Path(".") else None,
    )


def scan_ravdess(
    root: str | Path,
    modality: str | None = "video",
    channel: str | None = None,
    emotions: Iterable[str] | None = None,
    intensity: str | None = None,
    statement: int | None = None,
    repetition: int | None = None,
    actors: Iterable[str] | None = None,
    extensions: tuple[str, ...] = (".mp4", ".wav", ".csv"),
) -> list[RavdessName]:
    """Recordings under ``root`` (``Actor_XX/`` folders or flat) that match every filter.

    Files whose names are not RAVDESS names are skipped; a name under an ``Actor_XX`` folder
    of another actor is an error (a mislabelled copy). Sorted by actor, emotion, intensity,
    statement, repetition.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: no such folder")
    emotions = set(emotions) if emotions is not None else None
    actors = {f"{int(a):02d}" for a in actors} if actors is not None else None
    found = []
    for path in sorted(root.rglob("*")):
        if not path.is_file() or path.suffix.lower() not in extensions:
            continue
        try:
            rec = parse_ravdess_name(path)
        except RavdessNameError:
            continue
        folder = re.match(r"^Actor_(\d\d)$", path.parent.name)
        if folder and folder.group(1) != rec.actor:
            raise RavdessNameError(f"{path}: actor {rec.actor} inside {path.parent.name}/")
        rec = RavdessName(**{**rec.__dict__, "path": path})
        if (
            (modality and rec.modality != modality)
            or (channel and rec.channel != channel)
            or (emotions is not None and rec.emotion not in emotions)
            or (intensity and rec.intensity != intensity)
            or (statement and rec.statement != statement)
            or (repetition and rec.repetition != repetition)
            or (actors is not None and rec.actor not in actors)
        ):
            continue
        found.append(rec)
    order = list(EMOTION_CODES.values())
    return sorted(
        found,
        key=lambda r: (
            r.actor,
            order.index(r.emotion),
            r.intensity,
            r.statement,
            r.repetition,
            r.path.suffix if r.path else "",
        ),
    )
