"""The protocol's recruitment and data quality: which platform sends participants and where
they go back to, the catch trials, the device check and who the analysis keeps. Part of the
protocol (``emostudy.protocol`` re-exports every name)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal

from pydantic import Field, model_validator

from emostudy._schema import AnswerColumn, Frozen, LocalText, Name

__all__ = ["PLATFORM_IDS", "Recruitment", "CatchTrial", "DeviceCheck", "Quality"]

# The ids each recruitment platform puts in the study's entry URL, in its own spelling; the
# first one is the participant's id on that platform.
PLATFORM_IDS: dict[str, tuple[str, ...]] = {
    "prolific": ("PROLIFIC_PID", "STUDY_ID", "SESSION_ID"),
    "mturk": ("workerId", "assignmentId", "hitId"),
    "sona": ("id",),
}


_RETURN_URL = r"^https://[A-Za-z0-9.-]+(:[0-9]{1,5})?([/?#][^\s]*)?$"


class Recruitment(Frozen):
    """Where participants come from and where they go back to.

    ``completion_url`` (may contain ``{code}``, the completion code) receives a participant
    who finished; ``screenout_url`` one who declined consent or failed the checks.
    """

    platform: Literal["prolific", "mturk", "sona", "none"] = "none"
    # https, a plain host name (it also goes into the app's Content-Security-Policy).
    completion_url: str | None = Field(default=None, pattern=_RETURN_URL)
    screenout_url: str | None = Field(default=None, pattern=_RETURN_URL)

    @property
    def id_names(self) -> tuple[str, ...]:
        return PLATFORM_IDS.get(self.platform, ())

    @model_validator(mode="after")
    def _urls(self) -> Recruitment:
        if self.platform != "none" and self.completion_url is None:
            raise ValueError(f"recruitment on {self.platform} needs a completion_url")
        return self


class CatchTrial(Frozen):
    """An attention check: a stimulus shown with an instruction that names the answer
    (``answer``: the instructed value of one or more questions), whatever the face shows."""

    id: Name
    character: Name
    method: Name
    emotion: Name
    actor: str | None = Field(default=None, pattern=r"^[0-9]{2}$")  # default: the character's
    instruction: LocalText
    answer: dict[AnswerColumn, str | int] = Field(min_length=1)

    def passed(self, given: Mapping[str, Any]) -> bool:
        """Whether ``given`` (question id → the answer, as stored or as text) follows the
        instruction."""

        def same(got: Any, want: str | int) -> bool:
            if isinstance(want, str):
                return str(got) == want
            try:
                return float(got) == want  # 7, "7" and 7.0 alike
            except (TypeError, ValueError):
                return False

        return all(same(given.get(q), v) for q, v in self.answer.items())


class DeviceCheck(Frozen):
    """Checked in the browser before consent: the window's size in CSS pixels, and whether
    one of the study's own clips plays."""

    min_width: int = Field(default=0, ge=0, le=10_000)
    min_height: int = Field(default=0, ge=0, le=10_000)
    video: bool = False


class Quality(Frozen):
    """Who the analysis keeps, and who the app screens out.

    - A measured trial answered faster than ``min_rt_ms`` or slower than ``max_rt_ms`` is out
      of time; a participant with more than ``max_share_out_of_time`` of their measured
      trials out of time is excluded from every analysis (the report says who and why).
    - ``catch_trials`` are spread through each participant's order. A participant who fails
      more than ``max_catch_failures`` of them is excluded from the analysis; with
      ``on_catch_failure: screen_out`` the app also ends the session there and sends them to
      the screen-out URL.
    - ``device``: a participant whose browser fails the device check is screened out before
      consent.
    """

    min_rt_ms: float | None = Field(default=None, ge=0)
    max_rt_ms: float | None = Field(default=None, gt=0)
    max_share_out_of_time: float = Field(default=0.25, ge=0, le=1)
    catch_trials: tuple[CatchTrial, ...] = ()
    max_catch_failures: int = Field(default=0, ge=0)
    on_catch_failure: Literal["exclude", "screen_out"] = "exclude"
    device: DeviceCheck | None = None

    @model_validator(mode="after")
    def _bounds(self) -> Quality:
        if (
            self.min_rt_ms is not None
            and self.max_rt_ms is not None
            and self.min_rt_ms >= self.max_rt_ms
        ):
            raise ValueError("quality.min_rt_ms must be below quality.max_rt_ms")
        ids = [c.id for c in self.catch_trials]
        if len(set(ids)) != len(ids):
            raise ValueError(f"quality.catch_trials: ids must be unique, got {ids}")
        return self

    def catch(self, catch_id: str) -> CatchTrial:
        return next(c for c in self.catch_trials if c.id == catch_id)
