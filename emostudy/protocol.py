"""The study protocol as data: typed, frozen models and one validating loader.

Recruitment and quality are ``emostudy/recruitment.py``, the analysis plan
``emostudy/analysis_plan.py``, the shared base types ``emostudy/_schema.py``; every name is
importable from here.

``load_protocol(path)`` reads a YAML protocol (see ``protocols/mm23.yaml`` and
``docs/contracts.md``), validates it once and raises :class:`ProtocolError` naming the file,
the line and the key at fault. study_app and analysis both use it.
"""

from __future__ import annotations

import itertools
from collections import Counter
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from emostudy._schema import RAW_ANSWER_COLUMNS, AnswerColumn, Frozen, LocalText, Name
from emostudy.analysis_plan import AnalysisPlan, AnovaSpec, Measure
from emostudy.errors import InputError
from emostudy.manifest import stimulus_id
from emostudy.recruitment import PLATFORM_IDS, CatchTrial, DeviceCheck, Quality, Recruitment
from emostudy.userfiles import MAX_YAML_BYTES, check_yaml_aliases, read_user_text
from emostudy.vocabulary import EMOTIONS, HUMAN, MEDIA_KINDS, METHODS, RESPONSES, ROLES, Role

__all__ = [
    "ProtocolError",
    "Protocol",
    "Factor",
    "StudyCharacter",
    "TrialSet",
    "Question",
    "Trial",
    "AnalysisPlan",
    "AnovaSpec",
    "Measure",
    "Recruitment",
    "Quality",
    "CatchTrial",
    "DeviceCheck",
    "PLATFORM_IDS",
    "RAW_ANSWER_COLUMNS",
    "AnswerColumn",
    "Role",
    "load_protocol",
    "parse_protocol",
    "EMOTIONS",
    "RESPONSES",
    "METHODS",
    "ROLES",
]


class ProtocolError(InputError):
    """A protocol file that cannot be used, with where and why."""


class Factor(Frozen):
    kind: Literal["within", "between"]
    levels: tuple[Name, ...] = Field(min_length=2)
    labels: dict[str, LocalText] = {}
    assignment: Literal["balanced"] | None = None

    @model_validator(mode="after")
    def _check(self) -> Factor:
        dup = [v for v, c in Counter(self.levels).items() if c > 1]
        if dup:
            raise ValueError(f"levels repeat: {dup}")
        if self.assignment and self.kind != "between":
            raise ValueError("assignment applies to between factors only")
        extra = set(self.labels) - set(self.levels)
        if extra:
            raise ValueError(f"labels for unknown levels {sorted(extra)}")
        return self


class StudyCharacter(Frozen):
    """A character as the study names it (not the built one: ``stimuli_gen.characters``)."""

    id: Name
    role: Literal["primary", "secondary"]
    sex: Literal["female", "male"]
    actor: str = Field(pattern=r"^[0-9]{2}$", description="RAVDESS-style actor id driving it")


class TrialSet(Frozen):
    id: Name
    role: Role
    characters: tuple[Name, ...] = Field(min_length=1)
    methods: tuple[Name, ...] = Field(min_length=1)
    emotions: tuple[Name, ...] | Literal["all"] = "all"
    actor: str | None = Field(default=None, pattern=r"^[0-9]{2}$")


class Option(Frozen):
    value: Name
    label: LocalText
    key: str = Field(min_length=1, max_length=1)


class Question(Frozen):
    id: AnswerColumn
    type: Literal["choice", "scale"]
    text: LocalText
    options: tuple[Option, ...] = ()
    min: int | None = None
    max: int | None = None
    anchors: dict[int, LocalText] = {}

    @model_validator(mode="after")
    def _check(self) -> Question:
        if self.type == "choice" and not self.options:
            raise ValueError("a choice question needs options")
        if self.type == "scale":
            if self.min is None or self.max is None or self.min >= self.max:
                raise ValueError("a scale question needs min < max")
            bad = [a for a in self.anchors if not self.min <= a <= self.max]
            if bad:
                raise ValueError(f"anchors {bad} outside {self.min}..{self.max}")
        return self

    @property
    def scale(self) -> tuple[int, int]:
        """A scale question's (min, max); validated present and ordered."""
        if self.min is None or self.max is None:
            raise ValueError(f"question '{self.id}' is not a scale")
        return self.min, self.max


class PracticeTrial(Frozen):
    character: Name
    method: Name
    emotion: Name
    actor: str = Field(pattern=r"^[0-9]{2}$")


class Randomization(Frozen):
    order: Literal["random"] = "random"
    no_immediate_repeat: Name | None = None


class Assignment(Frozen):
    factor: Name
    method: Literal["balanced"] = "balanced"
    # A participant who started but has not answered for this long no longer holds a place.
    stale_after_minutes: int = Field(default=60, gt=0)


class Trial(BaseModel):
    """One stimulus a participant of a between-condition sees (resolved from trial sets)."""

    model_config = ConfigDict(frozen=True)
    trial_set: str
    role: str
    character: str
    method: str
    emotion: str
    actor: str
    kind: str
    catch_id: str | None = None  # an attention check (quality.catch_trials), else None

    @property
    def stimulus_id(self) -> str:
        return stimulus_id(self.character, self.method, self.emotion, self.kind, self.actor)

    @property
    def order_key(self) -> str:
        """How a participant's recorded trial order names this trial: the stimulus id, and
        for a catch trial (which may show a measured stimulus) the check's id before it."""
        return (
            self.stimulus_id
            if self.catch_id is None
            else f"catch:{self.catch_id}:{self.stimulus_id}"
        )


class Protocol(Frozen):
    id: Name
    version: str = Field(min_length=1)
    title: str
    languages: tuple[str, ...] = ("en",)
    factors: dict[Name, Factor]
    stimulus_kind_by: Name
    characters: tuple[StudyCharacter, ...] = Field(min_length=1)
    trial_sets: tuple[TrialSet, ...] = Field(min_length=1)
    practice: PracticeTrial
    questions: tuple[Question, ...] = Field(min_length=1)
    information_sheet: LocalText
    consent: dict[str, Any]
    instructions: LocalText
    randomization: Randomization = Randomization()
    assignment: Assignment
    analysis: AnalysisPlan
    expected_trials: int | None = None
    recruitment: Recruitment = Recruitment()
    quality: Quality = Quality()
    # A folder of imported characters (`emostudy characters import --library`), relative to
    # the protocol file; its characters may be listed in `characters` like ours.
    character_library: str | None = Field(default=None, min_length=1)

    @model_validator(mode="after")
    def _cross_check(self) -> Protocol:
        f = self.factors
        for name in ("character", "emotion", "method"):
            if name not in f or f[name].kind != "within":
                raise ValueError(f"factors must include '{name}' as a within factor")
        kind_factor = f.get(self.stimulus_kind_by)
        if kind_factor is None or kind_factor.kind != "between":
            raise ValueError(f"stimulus_kind_by '{self.stimulus_kind_by}' must be a between factor")
        bad = set(kind_factor.levels) - set(MEDIA_KINDS)
        if bad:
            raise ValueError(f"levels of '{self.stimulus_kind_by}' must be among {MEDIA_KINDS}")
        if self.assignment.factor not in f or f[self.assignment.factor].kind != "between":
            raise ValueError(f"assignment.factor '{self.assignment.factor}' is no between factor")
        unknown = set(f["emotion"].levels) - set(EMOTIONS)
        if unknown:
            raise ValueError(f"emotion levels {sorted(unknown)} are not among {EMOTIONS}")
        unknown = set(f["method"].levels) - set(METHODS[1:])
        if unknown:
            raise ValueError(f"method levels {sorted(unknown)} are not among {METHODS[1:]}")
        chars = {c.id: c for c in self.characters}
        if set(chars) != set(f["character"].levels):
            raise ValueError("characters must list exactly the levels of factor 'character'")
        if sum(c.role == "primary" for c in self.characters) != 1:
            raise ValueError("exactly one character must have role 'primary'")
        for ts in self.trial_sets:
            if ts.role == HUMAN:
                if ts.characters != (HUMAN,) or ts.methods != (HUMAN,) or not ts.actor:
                    raise ValueError(
                        f"trial set '{ts.id}': a human set has characters [human], "
                        "methods [human] and an actor"
                    )
                continue
            for c in ts.characters:
                if c not in chars or chars[c].role != ts.role:
                    raise ValueError(f"trial set '{ts.id}': '{c}' is not a {ts.role} character")
            bad = set(ts.methods) - set(f["method"].levels)
            if bad:
                raise ValueError(f"trial set '{ts.id}': unknown methods {sorted(bad)}")
        for ts in self.trial_sets:
            if ts.emotions != "all" and set(ts.emotions) - set(f["emotion"].levels):
                raise ValueError(f"trial set '{ts.id}': unknown emotions")
        ids = [q.id for q in self.questions]
        if sorted(ids) != sorted(RAW_ANSWER_COLUMNS):
            raise ValueError(f"questions must be exactly {list(RAW_ANSWER_COLUMNS)}")
        choice = next(q for q in self.questions if q.id == "response_expression")
        if tuple(o.value for o in choice.options) != RESPONSES:
            raise ValueError(f"response_expression options must be {list(RESPONSES)} in order")
        for key in ("version", "text"):
            if key not in self.consent:
                raise ValueError(f"consent needs '{key}'")
        p = self.practice
        if (
            p.character not in chars
            or p.method not in f["method"].levels
            or p.emotion not in f["emotion"].levels
        ):
            raise ValueError("practice trial names an unknown character, method or emotion")
        if self.randomization.no_immediate_repeat not in (None, "character", "emotion", "method"):
            raise ValueError(
                "randomization.no_immediate_repeat must be character, emotion or method"
            )
        a = self.analysis
        for m in a.measures.values():
            if m.target and m.target not in f:
                raise ValueError(f"measure target '{m.target}' is not a factor")
        for spec in a.anovas:
            for name in (*spec.within, *spec.between, *spec.split_by):
                if name not in f:
                    raise ValueError(f"analysis '{spec.id}': unknown factor '{name}'")
            for name in spec.within:
                if f[name].kind != "within":
                    raise ValueError(f"analysis '{spec.id}': '{name}' is not a within factor")
        for name in (*a.posthoc.effects, *a.confusion_by, a.figure_x, a.figure_hue):
            if name not in f:
                raise ValueError(f"analysis: unknown factor '{name}'")
        for catch in self.quality.catch_trials:
            where = f"quality.catch_trials '{catch.id}'"
            if (
                catch.character not in chars
                or catch.method not in f["method"].levels
                or catch.emotion not in f["emotion"].levels
            ):
                raise ValueError(f"{where}: names an unknown character, method or emotion")
            for qid, value in catch.answer.items():
                q = self.question(qid)
                ok = (
                    value in {o.value for o in q.options}
                    if q.type == "choice"
                    else isinstance(value, int) and q.scale[0] <= value <= q.scale[1]
                )
                if not ok:
                    raise ValueError(
                        f"{where}: answer {qid}={value!r} is not a possible answer to that question"
                    )
        n = len(self.trials(kind_factor.levels[0]))
        if self.expected_trials is not None and n != self.expected_trials:
            raise ValueError(
                f"the trial sets give {n} trials, expected_trials says {self.expected_trials}"
            )
        return self

    # -- derived views ------------------------------------------------------------------
    @property
    def between_factors(self) -> dict[str, Factor]:
        return {k: v for k, v in self.factors.items() if v.kind == "between"}

    @property
    def primary(self) -> StudyCharacter:
        return next(c for c in self.characters if c.role == "primary")

    def levels(self, factor: str) -> tuple[str, ...]:
        return self.factors[factor].levels

    def trials(self, condition: str) -> list[Trial]:
        """All measured trials for one level of the stimulus-kind factor, in protocol order."""
        if condition not in self.levels(self.stimulus_kind_by):
            raise ValueError(f"unknown {self.stimulus_kind_by} '{condition}'")
        chars = {c.id: c for c in self.characters}
        out = []
        for ts in self.trial_sets:
            emotions = self.levels("emotion") if ts.emotions == "all" else ts.emotions
            for c, m, e in itertools.product(ts.characters, ts.methods, emotions):
                actor = ts.actor or chars[c].actor
                out.append(
                    Trial(
                        trial_set=ts.id,
                        role=ts.role,
                        character=c,
                        method=m,
                        emotion=e,
                        actor=actor,
                        kind=condition,
                    )
                )
        return out

    def practice_trial(self, condition: str) -> Trial:
        p = self.practice
        return Trial(
            trial_set="practice",
            role=next(c.role for c in self.characters if c.id == p.character),
            character=p.character,
            method=p.method,
            emotion=p.emotion,
            actor=p.actor,
            kind=condition,
        )

    def catch_trial(self, condition: str, catch: CatchTrial) -> Trial:
        """The trial of one catch trial, for one level of the stimulus-kind factor."""
        char = next(c for c in self.characters if c.id == catch.character)
        return Trial(
            trial_set="catch",
            role=char.role,
            character=catch.character,
            method=catch.method,
            emotion=catch.emotion,
            actor=catch.actor or char.actor,
            kind=condition,
            catch_id=catch.id,
        )

    def question(self, qid: str) -> Question:
        return next(q for q in self.questions if q.id == qid)


def _line_of(node: yaml.Node | None, loc: tuple) -> int | None:
    """The 1-based line of the YAML node at pydantic location ``loc`` (deepest found)."""
    line = node.start_mark.line + 1 if node is not None else None
    for key in loc:
        if isinstance(node, yaml.MappingNode):
            nxt = next((v for k, v in node.value if k.value == str(key)), None)
            if nxt is None:
                break
            node = nxt
        elif isinstance(node, yaml.SequenceNode) and isinstance(key, int) and key < len(node.value):
            node = node.value[key]
        else:
            break
        line = node.start_mark.line + 1
    return line


def parse_protocol(text: str, source: str = "<protocol>") -> Protocol:
    """Validate protocol YAML ``text``; errors name ``source``, the line and the key."""
    check_yaml_aliases(text, source, ProtocolError)
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{source}:{mark.line + 1}" if mark else source
        raise ProtocolError(f"{where}: not valid YAML: {getattr(exc, 'problem', exc)}") from None
    if not isinstance(raw, dict):
        raise ProtocolError(f"{source}: a protocol is a YAML mapping at the top level")
    try:
        return Protocol.model_validate(raw)
    except ValidationError as exc:
        lines = []
        for err in exc.errors()[:10]:
            loc = tuple(err["loc"])
            key = ".".join(str(p) for p in loc) or "(top level)"
            msg = err["msg"].removeprefix("Value error, ")
            lines.append(f"{source}:{_line_of(root, loc)}: {key}: {msg}")
        raise ProtocolError("invalid protocol\n  " + "\n  ".join(lines)) from None


def load_protocol(path: str | Path) -> Protocol:
    """Read and validate a protocol YAML file (see :func:`parse_protocol`)."""
    path = Path(path)
    text = read_user_text(path, str(path), MAX_YAML_BYTES, ProtocolError)
    protocol = parse_protocol(text, source=str(path))
    if protocol.character_library is not None:
        library = (path.parent / protocol.character_library).resolve()
        if not library.is_dir():
            raise ProtocolError(f"{path}: character_library: {library} is not a folder")
        protocol = protocol.model_copy(update={"character_library": str(library)})
    return protocol
