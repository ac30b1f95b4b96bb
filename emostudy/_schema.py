"""What the protocol's models share: the frozen base model, a name, a localised text and the
raw CSV's answer columns. ``emostudy.protocol`` re-exports what users need."""

from __future__ import annotations

from typing import Annotated, Literal, get_args

from pydantic import BaseModel, ConfigDict, Field

# The raw CSV's answer columns, each a question's id; declared once, here.
AnswerColumn = Literal["response_expression", "intensity", "appeal"]
RAW_ANSWER_COLUMNS: tuple[str, ...] = get_args(AnswerColumn)

Name = Annotated[str, Field(pattern=r"^[a-z][a-z0-9_]*$", max_length=64)]
LocalText = dict[str, str]


class Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
