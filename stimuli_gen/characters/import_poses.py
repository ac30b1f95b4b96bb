"""An imported character's poses, in its own controllers: the map file a user may give, the
ARKit setup poses (which the baseline needs) and the seven emotion key poses, each with
where it came from (see :mod:`stimuli_gen.characters.importer`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from emostudy.errors import InputError
from emostudy.userfiles import MAX_YAML_BYTES, check_yaml_aliases, read_user_text
from emostudy.vocabulary import EMOTIONS
from stimuli_gen.characters.names import (
    VRM_PRESETS,
    arkit_name,
    emotion_name,
    emotion_part,
    viseme_name,
)
from stimuli_gen.characters.rig import Rig
from stimuli_gen.humans.arkit import ARKIT_52

__all__ = [
    "CharacterImportError",
    "read_map",
    "setup_poses",
    "emotion_poses",
    "poses_yaml",
    "ARKIT_RIG",
]

ARKIT_RIG = 30  # ARKit shapes matched: an ARKit-named rig


class CharacterImportError(InputError):
    """A character file or map this importer cannot use (named, with what is wrong)."""


# -- reading the map file ---------------------------------------------------------------------
def read_map(path: Path | None) -> dict:
    """A map file's names, arkit and emotions sections, checked (empty without a file)."""
    if path is None:
        return {"names": {}, "arkit": {}, "emotions": {}}
    text = read_user_text(path, f"{path} (the map file)", MAX_YAML_BYTES, CharacterImportError)
    check_yaml_aliases(text, str(path), CharacterImportError)
    try:
        data = yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        raise CharacterImportError(f"{path}: the map file is not YAML: {exc}") from None
    if not isinstance(data, dict) or set(data) - {"names", "arkit", "emotions"}:
        raise CharacterImportError(
            f"{path}: a map file has the keys names, arkit and emotions "
            f"(got {sorted(data) if isinstance(data, dict) else type(data)})"
        )
    out = {k: data.get(k) or {} for k in ("names", "arkit", "emotions")}
    for k, v in out["names"].items():
        if v not in ARKIT_52:
            raise CharacterImportError(f"{path}: names.{k}: {v!r} is not an ARKit shape name")
    for section, known in (("arkit", ARKIT_52), ("emotions", EMOTIONS)):
        for k, pose in out[section].items():
            if k not in known:
                raise CharacterImportError(
                    f"{path}: {section}.{k}: not "
                    f"{'an ARKit shape' if section == 'arkit' else 'an emotion'}"
                    f" (one of {', '.join(known[:7])}, …)"
                )
            if not isinstance(pose, dict) or not all(
                isinstance(v, (int, float)) for v in pose.values()
            ):
                raise CharacterImportError(f"{path}: {section}.{k}: give controller: value pairs")
    return out


def _check_pose(pose: dict, rig: Rig, where: str) -> dict[str, float]:
    unknown = sorted(set(pose) - set(rig.names))
    if unknown:
        raise CharacterImportError(
            f"{where}: unknown controller(s) {unknown} (this character's: "
            f"{', '.join(rig.names[:12])}{', …' if len(rig.names) > 12 else ''})"
        )
    return {k: float(v) for k, v in pose.items()}


def setup_poses(
    rig: Rig,
    targets: list[str],
    vrm_ex: dict[str, dict],
    bone_poses: dict[str, dict[str, float]],
    mapping: dict,
    map_path: str | Path | None,
) -> tuple[dict[str, list[str]], dict[str, dict[str, float]]]:
    """The ARKit setup poses: name matches, then VRM presets, then visemes, then the bones'
    poses, then the map file's; and which targets matched each ARKit name."""
    arkit_of: dict[str, list[str]] = {}
    for t in targets:
        a = mapping["names"].get(t) or arkit_name(t)
        if a:
            arkit_of.setdefault(a, []).append(t)
    arkit: dict[str, dict[str, float]] = {a: {t: 1.0 for t in ts} for a, ts in arkit_of.items()}
    for name, binds in vrm_ex.items():
        for a in VRM_PRESETS.get(name.lower(), ("", ()))[1]:
            if a not in arkit and binds:
                arkit[a] = dict(binds)
    for t in targets:  # a viseme stands in for the mouth shape it makes (aa: jawOpen)
        for a in VRM_PRESETS.get(viseme_name(t) or "", ("", ()))[1]:
            arkit.setdefault(a, {t: 1.0})
    for a, pose in bone_poses.items():
        arkit.setdefault(a, pose)
    for a, pose in mapping["arkit"].items():
        arkit[a] = _check_pose(pose, rig, f"{map_path}: arkit.{a}")
    return arkit_of, arkit


def emotion_poses(
    rig: Rig,
    arkit: dict[str, dict[str, float]],
    vrm_ex: dict[str, dict],
    targets: list[str],
    mapped: dict,
    map_path,
) -> tuple[dict, dict]:
    """The seven key poses and where each came from: the map file's, else the artist's
    (VRM expressions, then targets named for an emotion, whole or by face part), else
    FACS prototypes through the ARKit setup poses (the paper's key poses are artists')."""
    poses: dict[str, dict[str, float]] = {"neutral": {}}
    source = {"neutral": "the rest pose"}
    for name, binds in vrm_ex.items():
        preset = VRM_PRESETS.get(name.lower(), ("", ()))[0] or emotion_name(name)
        if preset and preset not in source and binds:
            poses[preset], source[preset] = dict(binds), f"VRM expression {name!r}"
    for e, (pose, where) in _named_targets(targets).items():
        if e not in source:
            poses[e], source[e] = pose, where
    if len(arkit) >= ARKIT_RIG:
        for e in EMOTIONS[1:]:
            if e not in source:
                poses[e], source[e] = _prototype_pose(rig, arkit, e), "FACS prototypes"
    for e, pose in mapped.items():
        poses[e] = _check_pose(pose, rig, f"{map_path}: emotions.{e}")
        source[e] = "the map file"
    missing = [e for e in EMOTIONS if e not in poses]
    if missing:
        raise CharacterImportError(
            f"no key pose for {', '.join(missing)}: the rig has {len(arkit)} of the 52 ARKit "
            f"shapes (FACS prototypes need {ARKIT_RIG}) and no expression named for "
            f"{'them' if len(missing) > 1 else 'it'}; give them in a map file (--map) as "
            f"emotions: {{{missing[0]}: {{<controller>: <value>, …}}}}"
        )
    return {e: poses[e] for e in EMOTIONS}, {e: source[e] for e in EMOTIONS}


def _named_targets(targets: list[str]) -> dict[str, tuple[dict[str, float], str]]:
    """Emotion → (pose, source) from targets named for it: a whole-face one
    (``Fcl_ALL_Angry``, ``Angry``) as it is, else its face parts together
    (``Fcl_BRW_Angry`` + ``Fcl_EYE_Angry`` + ``Fcl_MTH_Angry``)."""
    whole: dict[str, str] = {}
    parts: dict[str, dict[str, str]] = {}
    for t in targets:
        e = emotion_name(t)
        if not e or e == "neutral":
            continue
        part = emotion_part(t)
        if part is None:
            whole.setdefault(e, t)
        else:
            parts.setdefault(e, {}).setdefault(part, t)
    out = {e: ({t: 1.0}, f"target {t!r}") for e, t in whole.items()}
    for e, by_part in parts.items():
        if e not in out:
            ts = list(by_part.values())
            out[e] = ({t: 1.0 for t in ts}, "targets " + " + ".join(repr(t) for t in ts))
    return out


def _prototype_pose(rig: Rig, arkit: dict[str, dict[str, float]], emotion: str) -> dict:
    """Emotion ``emotion``'s FACS prototype through the rig's ARKit setup poses."""
    from stimuli_gen.characters.catalog import prototype_weights

    x = np.zeros(len(rig.names))
    for a, v in zip(ARKIT_52, prototype_weights(emotion), strict=True):
        if v and a in arkit:
            x += v * rig.vector(arkit[a])
    x = np.clip(x, rig.lower, rig.upper)
    return {n: round(float(v), 4) for n, v in zip(rig.names, x, strict=True) if abs(v) > 1e-4}


def poses_yaml(cid: str, emotions: dict, arkit: dict, sources: dict) -> str:
    head = (
        f"# {cid}: its seven emotion key poses and its ARKit setup poses, in its own\n"
        "# controllers (rig.json). Edit them; `emostudy train --character` reads them.\n"
        "# Where each key pose came from: "
        + "; ".join(f"{e} {s}" for e, s in sources.items())
        + "\n"
    )
    return head + yaml.safe_dump(
        {"schema": "emostudy.poses/1", "character": cid, "emotions": emotions, "arkit": arkit},
        sort_keys=False,
    )
