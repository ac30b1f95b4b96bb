"""The study's words, declared once: every part and every contract takes them from here
(the protocol module re-exports them). Each is a ``Literal`` type for the models and the
type checker, and the same words as a plain tuple."""

from typing import Literal, get_args

__all__ = [
    "EMOTIONS",
    "RESPONSES",
    "METHODS",
    "ROLES",
    "MEDIA_KINDS",
    "HUMAN",
    "Emotion",
    "Method",
    "Role",
    "MediaKind",
]

Emotion = Literal["neutral", "anger", "sadness", "fear", "disgust", "happiness", "surprise"]
# The method and character of the actors' own recordings.
Method = Literal["human", "baseline", "interpolation", "blendshape"]
Role = Literal["human", "primary", "secondary"]
MediaKind = Literal["image", "video"]

EMOTIONS: tuple[str, ...] = get_args(Emotion)
RESPONSES: tuple[str, ...] = (*EMOTIONS, "other")
HUMAN = "human"
METHODS: tuple[str, ...] = get_args(Method)
ROLES: tuple[str, ...] = get_args(Role)
MEDIA_KINDS: tuple[str, ...] = get_args(MediaKind)
