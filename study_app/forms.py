"""What a participant's browser posts, typed and checked before anything is stored: a
trial's answer, the device check's measurements. A field that cannot be used is an
:class:`AnswerError` naming it (the app answers 400). The browser can be crafted: nothing
here trusts it beyond the field's type and bounds."""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

__all__ = [
    "AnswerError",
    "ascii_whole",
    "parse_answer",
    "parse_device",
    "device_problems",
    "VIDEO_OUTCOMES",
]

_MAX_EVENTS_CHARS = 4000
# What the device check may say of the study's clip.
VIDEO_OUTCOMES = ("played", "failed", "timeout", "unsupported", "skipped")


class AnswerError(ValueError):
    """A form field that cannot be stored; the app answers 400 naming it."""

    def __init__(self, field: str, message: str):
        super().__init__(f"field '{field}': {message}")
        self.field = field


_WHOLE = re.compile(r"[0-9]{1,9}")  # ASCII digits only: no '²', no '٣'
_DECIMAL = re.compile(r"-?[0-9]{1,9}(\.[0-9]{1,6})?")  # a sign, to say "outside"


def ascii_whole(raw: str, field: str, lo: int, hi: int) -> int:
    """``raw`` as a whole number in ``lo..hi``, written in ASCII digits (str.isdigit and
    int() accept other scripts' digits and superscripts), else an :class:`AnswerError`."""
    if not _WHOLE.fullmatch(raw) or not lo <= int(raw) <= hi:
        raise AnswerError(field, f"{raw[:20]!r} is not a whole number in {lo}..{hi}")
    return int(raw)


def parse_answer(form: Mapping[str, str], protocol) -> dict[str, Any]:
    """The submitted answer, typed and checked against the protocol's questions."""
    out: dict[str, Any] = {}
    for q in protocol.questions:
        raw = (form.get(q.id) or "").strip()
        if not raw:
            raise AnswerError(q.id, "is missing; answer all three questions")
        if q.type == "choice":
            if raw not in {o.value for o in q.options}:
                raise AnswerError(q.id, f"{raw!r} is not one of the options")
            out[q.id] = raw
        else:
            out[q.id] = ascii_whole(raw, q.id, *q.scale)
    for name, required in (("rt_ms", True), ("video_started_ms", False)):
        raw = (form.get(name) or "").strip()
        if not raw:
            if required:
                raise AnswerError(name, "is missing (this study needs JavaScript)")
            out[name] = None
            continue
        if not _DECIMAL.fullmatch(raw):
            raise AnswerError(name, f"{raw[:20]!r} is not a number of milliseconds")
        value = float(raw)
        if not 0 <= value < 86_400_000:
            raise AnswerError(name, f"{raw!r} is outside 0..86400000 ms")
        out[name] = round(value, 1)
    events = form.get("playback_events") or ""
    if len(events) > _MAX_EVENTS_CHARS:
        raise AnswerError("playback_events", f"longer than {_MAX_EVENTS_CHARS} characters")
    out["playback_events"] = events or None
    err = (form.get("playback_error") or "false").lower()
    if err not in ("true", "false"):
        raise AnswerError("playback_error", f"{err!r} is not true/false")
    out["playback_error"] = err == "true"
    return out


def parse_device(form: Mapping[str, str]) -> dict[str, Any]:
    """The device check's measurements: the window's size and what the clip did."""
    measured: dict[str, Any] = {
        name: ascii_whole(form.get(name, ""), name, 0, 100_000) for name in ("width", "height")
    }
    video = form.get("video", "")
    if video not in VIDEO_OUTCOMES:
        raise AnswerError("video", f"{video[:20]!r} is not one of {', '.join(VIDEO_OUTCOMES)}")
    measured["video"] = video
    return measured


def device_problems(measured: dict[str, Any], device) -> list[str]:
    """Why a device fails the protocol's check (``quality.device``); none if it passes."""
    out = []
    if measured["width"] < device.min_width or measured["height"] < device.min_height:
        out.append(
            f"window {measured['width']}x{measured['height']} is smaller than "
            f"{device.min_width}x{device.min_height}"
        )
    if device.video and measured["video"] != "played":
        out.append(f"the study's video did not play ({measured['video']})")
    return out
