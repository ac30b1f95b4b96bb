"""Standard glTF 2.0 (and VRM 1.0) for other tools: a skin with joints, named morph targets.

:func:`gltf_write.save_glb` writes a skin of bones and morph targets named in
``mesh.extras.targetNames``; this module adds what a character from another tool carries:
any bones (Hips, Spine, Head, Jaw, LeftEye, RightEye) and, for VRM, the ``VRMC_vrm`` (1.0) or
``VRM`` (0.x) extension with humanoid bones and expression presets bound to morph targets.

:func:`arkit_head` authors a stylised head with the 52 ARKit blend shapes from one of our
generated faces: each ARKit shape baked as a morph target (what the ``arkit`` table of
``expressions.yaml`` does to the face, joints included), and the jaw, the eyes and the head
as bones. It is the ARKit-named character of the importer's proof, as a lab's Ready Player
Me-style head or VRoid-style avatar would arrive.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from stimuli_gen.characters.gltf_write import Bone, save_glb
from stimuli_gen.characters.mesh import Mesh
from stimuli_gen.humans.arkit import ARKIT_52

__all__ = ["save_standard_glb", "arkit_head", "ArkitHead"]


@dataclass
class ArkitHead:
    mesh: Mesh  # targets named by ARKit (camelCase)
    bones: list[Bone]
    expressions: dict[str, dict[str, float]] = field(default_factory=dict)  # VRM presets


def save_standard_glb(
    mesh: Mesh,
    path: str | Path,
    name: str,
    bones: list[Bone],
    expressions: dict[str, dict[str, float]] | None = None,
    vrm: str | None = None,
) -> Path:
    """Write ``mesh`` with a skin of ``bones`` (the one with ``weights=None`` takes what the
    others leave) as a .glb, or as a ``.vrm`` with ``vrm="1.0"`` or ``"0.x"`` (which faces
    -Z, as VRM 0.x avatars do: the mesh and bones are turned about Y)."""
    if vrm == "0.x":
        turn = np.diag([-1.0, 1.0, -1.0])
        mesh = Mesh(
            mesh.positions @ turn.T.astype(np.float32),
            mesh.colors,
            mesh.faces,
            {k: t @ turn.T.astype(np.float32) for k, t in mesh.targets.items()},
        )
        bones = [replace(b, origin=turn @ b.origin) for b in bones]
    names = list(mesh.targets)
    add = None if vrm is None else {"1.0": _add_vrm1, "0.x": _add_vrm0}.get(vrm)
    if vrm is not None and add is None:
        raise ValueError(f"vrm must be '1.0' or '0.x', not {vrm!r}")
    extend = (
        None
        if add is None
        else (lambda gltf, node_of, _: add(gltf, name, bones, node_of, names, expressions or {}))
    )
    return save_glb(
        mesh, path, name, bones=bones, extend=extend, generator="emostudy standard_gltf"
    )


# VRM 0.x has presets for these; the others are groups with presetName "unknown".
_VRM0_PRESET = {"happy": "joy", "angry": "angry", "sad": "sorrow", "blink": "blink", "aa": "a"}


def _add_vrm0(
    gltf: dict,
    name: str,
    bones: list[Bone],
    index: dict,
    names: list[str],
    expressions: dict[str, dict[str, float]],
) -> None:
    slot = {t: k for k, t in enumerate(names)}
    groups = [
        {
            "name": preset.capitalize(),
            "presetName": _VRM0_PRESET.get(preset, "unknown"),
            "binds": [
                {"mesh": 0, "index": slot[t], "weight": round(100 * float(v), 2)}
                for t, v in binds.items()
                if v > 0
            ],
            "isBinary": False,
        }
        for preset, binds in expressions.items()
    ]
    gltf["extensionsUsed"] = ["VRM"]
    gltf["extensions"] = {
        "VRM": {
            "specVersion": "0.0",
            "exporterVersion": "emostudy",
            "meta": {
                "title": name,
                "version": "1",
                "author": "emostudy",
                "allowedUserName": "Everyone",
                "licenseName": "CC0",
            },
            "humanoid": {
                "humanBones": [
                    {"bone": b.vrm, "node": index[b.name], "useDefaultValues": True}
                    for b in bones
                    if b.vrm
                ]
            },
            "blendShapeMaster": {"blendShapeGroups": groups},
        }
    }


def _add_vrm1(
    gltf: dict,
    name: str,
    bones: list[Bone],
    index: dict,
    names: list[str],
    expressions: dict[str, dict[str, float]],
) -> None:
    slot = {t: k for k, t in enumerate(names)}
    presets = {}
    for preset, binds in expressions.items():
        presets[preset] = {
            "morphTargetBinds": [
                {"node": 0, "index": slot[t], "weight": round(float(v), 4)}
                for t, v in binds.items()
                if v > 0
            ],
            "isBinary": False,
        }
    gltf["extensionsUsed"] = ["VRMC_vrm"]
    gltf["extensions"] = {
        "VRMC_vrm": {
            "specVersion": "1.0",
            "meta": {
                "name": name,
                "version": "1",
                "authors": ["emostudy"],
                "licenseUrl": "https://vrm.dev/licenses/1.0/",
                "avatarPermission": "everyone",
                "commercialUsage": "corporation",
                "allowRedistribution": True,
                "modification": "allowModificationRedistribution",
            },
            "humanoid": {"humanBones": {b.vrm: {"node": index[b.name]} for b in bones if b.vrm}},
            "expressions": {"preset": presets},
        }
    }


def arkit_head(aid: str = "41", spelling: str = "camel") -> ArkitHead:
    """A stylised head (generated face ``aid``, with larger eyes and a rounder head) with the
    52 ARKit shapes as morph targets and head, jaw and eye bones.

    ``spelling`` names the targets as exporters do: ``camel`` (``eyeBlinkLeft``),
    ``pascal`` (``EyeBlinkLeft``) or ``suffix`` (``eyeBlink_L``).
    """
    from stimuli_gen.characters.catalog import Actor, prototype_weights
    from stimuli_gen.characters.face import build_face
    from stimuli_gen.humans.identities import generated_params

    sex, params = generated_params(aid)
    params = replace(
        params,
        eye_radius=params.eye_radius * 1.45,
        head=(params.head[0] * 1.06, params.head[1] * 0.94, params.head[2]),
        mouth_width=params.mouth_width * 1.15,
    )
    face = Actor(aid, sex, params, build_face(params))
    m = face.mesh
    base = face.pose(np.zeros(len(ARKIT_52))).astype(np.float64)
    targets = {}
    for k, a in enumerate(ARKIT_52):
        one = np.zeros(len(ARKIT_52))
        one[k] = 1.0
        targets[_spell(a, spelling)] = (face.pose(one) - base).astype(np.float32)
    mesh = Mesh(base.astype(np.float32), m.colors, m.faces, targets)
    j = m.joints
    bones = [
        Bone("Hips", np.array([0.0, -2.2, -0.2]), np.zeros(len(base)), vrm="hips"),
        Bone("Spine", np.array([0.0, -1.8, -0.2]), np.zeros(len(base)), "Hips", "spine"),
        Bone("Head", np.asarray(j["headPitch"].origin, float), None, "Spine", "head"),
        Bone("Jaw", np.asarray(j["jaw"].origin, float), j["jaw"].weights, "Head", "jaw"),
        Bone(
            "LeftEye",
            np.asarray(j["eyeYaw_L"].origin, float),
            j["eyeYaw_L"].weights,
            "Head",
            "leftEye",
        ),
        Bone(
            "RightEye",
            np.asarray(j["eyeYaw_R"].origin, float),
            j["eyeYaw_R"].weights,
            "Head",
            "rightEye",
        ),
    ]
    expressions = {}
    for preset, emotion in (
        ("happy", "happiness"),
        ("angry", "anger"),
        ("sad", "sadness"),
        ("surprised", "surprise"),
    ):
        w = prototype_weights(emotion)
        expressions[preset] = {
            _spell(a, spelling): float(v) for a, v in zip(ARKIT_52, w, strict=True) if v > 0.05
        }
    expressions["blink"] = {
        _spell("eyeBlinkLeft", spelling): 1.0,
        _spell("eyeBlinkRight", spelling): 1.0,
    }
    expressions["aa"] = {_spell("jawOpen", spelling): 1.0}
    return ArkitHead(mesh, bones, expressions)


def _spell(name: str, spelling: str) -> str:
    if spelling == "pascal":
        return name[0].upper() + name[1:]
    if spelling == "suffix":
        for side, s in (("Left", "_L"), ("Right", "_R")):
            if name.endswith(side) and name not in (
                "mouthLeft",
                "mouthRight",
                "jawLeft",
                "jawRight",
            ):
                return name[: -len(side)] + s
    return name
