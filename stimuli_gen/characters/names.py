"""Blend-shape names as users' files spell them, matched to ARKit's 52 and to our emotions.

A morph target matches an ARKit shape whatever the exporter did to the name: a prefix path
(``blendShape1.eyeBlinkLeft``, ``Head|EyeBlink_L``, ``A01_Brow_Inner_Up``), camelCase or
PascalCase or snake_case, and sides as ``Left``/``Right``, ``_L``/``_R``, ``.L``/``.R`` or
``L``/``R``. VRM's expression presets (0.x ``blendShapeGroups`` and 1.0 ``expressions``)
are matched by :data:`VRM_PRESETS`. An artist's emotion targets are read whole
(``Fcl_ALL_Angry``, ``Sad``) or by face part (VRoid's ``Fcl_BRW_Angry``, ``Fcl_EYE_Angry``,
``Fcl_MTH_Angry``); visemes (Oculus' ``viseme_aa``, VRoid's ``Fcl_MTH_A``) are visemes.
"""

from __future__ import annotations

import re

from stimuli_gen.humans.arkit import ARKIT_52

__all__ = ["arkit_name", "emotion_name", "emotion_part", "viseme_name", "VRM_PRESETS"]

_CANON = {n.lower(): n for n in ARKIT_52}
_SIDE = re.compile(r"^(?P<stem>.*?)[_.\s-]?(?P<side>left|right|l|r)$")

# VRM presets → what they are in our terms: an emotion, or ARKit shapes at 1.
VRM_PRESETS: dict[str, tuple[str, tuple[str, ...]]] = {
    # 1.0 names                           0.x names
    "happy": ("happiness", ()),
    "joy": ("happiness", ()),
    "angry": ("anger", ()),
    "sad": ("sadness", ()),
    "sorrow": ("sadness", ()),
    "surprised": ("surprise", ()),
    "neutral": ("neutral", ()),
    "blink": ("", ("eyeBlinkLeft", "eyeBlinkRight")),
    "blinkleft": ("", ("eyeBlinkLeft",)),
    "blink_l": ("", ("eyeBlinkLeft",)),
    "blinkright": ("", ("eyeBlinkRight",)),
    "blink_r": ("", ("eyeBlinkRight",)),
    "aa": ("", ("jawOpen",)),
    "a": ("", ("jawOpen",)),
    "ou": ("", ("mouthFunnel",)),
    "u": ("", ("mouthFunnel",)),
    "oh": ("", ("mouthPucker",)),
    "o": ("", ("mouthPucker",)),
    "ih": ("", ("mouthStretchLeft", "mouthStretchRight")),
    "i": ("", ("mouthStretchLeft", "mouthStretchRight")),
    "lookup": ("", ("eyeLookUpLeft", "eyeLookUpRight")),
    "lookdown": ("", ("eyeLookDownLeft", "eyeLookDownRight")),
}

# Names users give emotion targets (RobotExpressive's Angry, Sad, Surprised).
_EMOTION_WORDS = {
    "neutral": "neutral",
    "angry": "anger",
    "anger": "anger",
    "mad": "anger",
    "sad": "sadness",
    "sadness": "sadness",
    "sorrow": "sadness",
    "fear": "fear",
    "afraid": "fear",
    "scared": "fear",
    "fearful": "fear",
    "disgust": "disgust",
    "disgusted": "disgust",
    "happy": "happiness",
    "happiness": "happiness",
    "joy": "happiness",
    "smile": "happiness",
    "surprise": "surprise",
    "surprised": "surprise",
}


def _key(name: str) -> str:
    return re.sub(r"[^a-z0-9]", "", name.lower())


def arkit_name(name: str) -> str | None:
    """The ARKit shape a morph target's name means, or ``None``."""
    base = _strip_path(name)
    key = _key(base)
    if key in _CANON:
        return _CANON[key]
    m = _SIDE.match(base.lower())
    if m and m.group("stem"):
        side = "left" if m.group("side").startswith("l") else "right"
        key = _key(m.group("stem")) + side
        if key in _CANON:
            return _CANON[key]
    # Exporters that prefix a numbered code (CC4's "A01_", Maya's "bs_").
    stripped = re.sub(r"^(a\d+|bs|blendshape\d*|arkit)[_\s]*", "", base, flags=re.I)
    return arkit_name(stripped) if stripped != base and stripped else None


def _strip_path(name: str) -> str:
    """The name without a mesh or group prefix (``Head|x``, ``blendShape1.x``, ``Mesh:x``);
    a trailing ``.L``/``.R`` side is not a prefix."""
    name = re.split(r"[|:/]", name.strip())[-1]
    side = re.search(r"\.([lLrR])$", name)
    if side:
        return name[: side.start()].split(".")[-1] + "_" + side.group(1)
    return name.split(".")[-1]


def emotion_name(name: str) -> str | None:
    """The emotion a target's or a VRM preset's name means (``Angry``, ``Fcl_ALL_Joy``),
    or None."""
    base = _strip_path(name)
    # VRoid spells them Fcl_ALL_Angry, Fcl_ALL_Joy: the last word counts.
    return _EMOTION_WORDS.get(_key(base)) or _EMOTION_WORDS.get(_key(base.split("_")[-1]))


# The face part a VRoid-style emotion target moves (Fcl_BRW_Angry: the brows only).
_PART = re.compile(r"(^|_)(brw|brow|brows|eye|eyes|mth|mouth)_", re.I)
_OCULUS = ("sil", "pp", "ff", "th", "dd", "kk", "ch", "ss", "nn", "rr", "aa", "e", "i", "o", "u")


def emotion_part(name: str) -> str | None:
    """The face part of an emotion target made by parts (``Fcl_BRW_Angry`` → ``brw``), or
    None for a whole-face one (``Fcl_ALL_Angry``, ``Angry``).

    >>> emotion_part("Fcl_BRW_Angry"), emotion_part("Fcl_ALL_Angry")
    ('brw', None)
    """
    m = _PART.search(_strip_path(name))
    return m.group(2).lower() if m and emotion_name(name) else None


def viseme_name(name: str) -> str | None:
    """The viseme a target is (Oculus' ``viseme_aa`` → ``aa``, VRoid's ``Fcl_MTH_A`` →
    ``a``), or None.

    >>> viseme_name("viseme_PP"), viseme_name("Fcl_MTH_O"), viseme_name("mouthClose")
    ('pp', 'o', None)
    """
    base = _strip_path(name).lower()
    m = re.fullmatch(r"(?:viseme|vrc\.v)[_ ]?([a-z]+)", base)
    if m and m.group(1) in _OCULUS:
        return m.group(1)
    m = re.fullmatch(r"fcl_mth_([aiueo])", base)
    return m.group(1) if m else None
