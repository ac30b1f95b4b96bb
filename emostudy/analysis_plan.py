"""The protocol's analysis plan: what each measure scores, the ANOVAs with their factors,
the post hocs and what the report draws. Part of the protocol (``emostudy.protocol``
re-exports every name); checked against the protocol's factors by it."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from emostudy._schema import AnswerColumn, Frozen, Name
from emostudy.vocabulary import Role

__all__ = ["Measure", "AnovaSpec", "PosthocSpec", "AnalysisPlan"]


class Measure(Frozen):
    kind: Literal["match", "rating"]
    column: AnswerColumn
    target: Name | None = None
    label: str

    @model_validator(mode="after")
    def _check(self) -> Measure:
        if self.kind == "match" and not self.target:
            raise ValueError("a match measure needs a target column (e.g. emotion)")
        return self


class AnovaSpec(Frozen):
    id: Name
    title: str
    roles: tuple[Role, ...] = ("primary", "secondary")
    split_by: tuple[Name, ...] = ()
    within: tuple[Name, ...] = Field(min_length=1)
    between: tuple[Name, ...] = ()


class PosthocSpec(Frozen):
    adjust: Literal["bonferroni", "holm", "none"] = "bonferroni"
    effects: tuple[Name, ...] = ()


class AnalysisPlan(Frozen):
    measures: dict[Name, Measure] = Field(min_length=1)
    anovas: tuple[AnovaSpec, ...] = Field(min_length=1)
    correction: Literal["auto", "gg", "hf", "none"] = "auto"
    ss_type: Literal[2, 3] = 3
    alpha: float = Field(default=0.05, gt=0, lt=1)
    posthoc: PosthocSpec = PosthocSpec()
    confusion_by: tuple[Name, ...] = ("media", "method")
    figure_x: Name = "character"
    figure_hue: Name = "method"
