"""Standard glTF 2.0 (and VRM 1.0) for other tools: a skin with joints, named morph targets.

Our own ``.glb`` layout (:mod:`gltf`) keeps joints as custom per-vertex attributes, which
only we read. This writer gives what Blender, three.js and VRM tools read: a node hierarchy
of bones, a skin (``JOINTS_0``/``WEIGHTS_0``, inverse bind matrices), morph targets named in
``mesh.extras.targetNames``, and for VRM 1.0 the ``VRMC_vrm`` extension with humanoid bones
and expression presets bound to morph targets.

:func:`arkit_head` authors a stylised head with the 52 ARKit blend shapes from one of our
generated faces: each ARKit shape baked as a morph target (what the ``arkit`` table of
``expressions.yaml`` does to the face, joints included), and the jaw, the eyes and the head
as bones. It is the ARKit-named character of the importer's proof, as a lab's Ready Player
Me-style head or VRoid-style avatar would arrive.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from emostudy.atomic import atomic_write_bytes
from stimuli_gen.characters.mesh import Mesh, vertex_normals
from stimuli_gen.humans.arkit import ARKIT_52

__all__ = ["Bone", "save_standard_glb", "arkit_head", "ArkitHead"]


@dataclass
class Bone:
    name: str
    origin: np.ndarray                     # world position (rest)
    weights: np.ndarray | None = None      # per-vertex skin weight (None: the remainder)
    parent: str | None = None
    vrm: str | None = None                 # its VRM humanoid bone name


@dataclass
class ArkitHead:
    mesh: Mesh                             # targets named by ARKit (camelCase)
    bones: list[Bone]
    expressions: dict[str, dict[str, float]] = field(default_factory=dict)   # VRM presets


def _pad(b: bytes, fill: bytes = b"\0") -> bytes:
    return b + fill * (-len(b) % 4)


def save_standard_glb(mesh: Mesh, path: str | Path, name: str, bones: list[Bone],
                      target_names: list[str] | None = None,
                      expressions: dict[str, dict[str, float]] | None = None,
                      vrm: str | None = None) -> Path:
    """Write ``mesh`` with a skin of ``bones`` (the first with ``weights=None`` takes what
    the others leave) as a .glb, or as a ``.vrm`` with ``vrm="1.0"`` or ``"0.x"`` (which
    faces -Z, as VRM 0.x avatars do: the mesh and bones are turned about Y)."""
    if vrm == "0.x":
        turn = np.diag([-1.0, 1.0, -1.0])
        mesh = Mesh(mesh.positions @ turn.T.astype(np.float32), mesh.colors, mesh.faces,
                    {k: t @ turn.T.astype(np.float32) for k, t in mesh.targets.items()})
        bones = [replace(b, origin=turn @ b.origin) for b in bones]
    blob = bytearray()
    views, accessors = [], []

    def add(array: np.ndarray, kind: str, comp: int, target: int | None = None,
            minmax: bool = False) -> int:
        while len(blob) % 4:
            blob.append(0)
        data = np.ascontiguousarray(array).tobytes()
        view = {"buffer": 0, "byteOffset": len(blob), "byteLength": len(data)}
        if target:
            view["target"] = target
        blob.extend(data)
        views.append(view)
        acc = {"bufferView": len(views) - 1, "componentType": comp,
               "count": int(array.shape[0]), "type": kind}
        if minmax:
            acc["min"] = np.asarray(array).min(0).tolist()
            acc["max"] = np.asarray(array).max(0).tolist()
        accessors.append(acc)
        return len(accessors) - 1

    pos = np.ascontiguousarray(mesh.positions, dtype=np.float32)
    n = len(pos)
    # Skin weights: the named bones' own, the rest to the remainder bone; four per vertex.
    rest = next(k for k, b in enumerate(bones) if b.weights is None)
    w = np.zeros((n, len(bones)), dtype=np.float64)
    for k, b in enumerate(bones):
        if b.weights is not None:
            w[:, k] = b.weights
    over = w.sum(1)
    w[over > 1] /= over[over > 1, None]
    w[:, rest] = 1.0 - w.sum(1)
    order = np.argsort(-w, axis=1, kind="stable")[:, :4]
    joints = np.sort(order, axis=1)
    weights = np.take_along_axis(w, joints, 1)
    weights /= weights.sum(1, keepdims=True)
    attributes = {
        "POSITION": add(pos, "VEC3", 5126, 34962, minmax=True),
        "NORMAL": add(vertex_normals(pos, mesh.faces), "VEC3", 5126, 34962),
        "COLOR_0": add(np.ascontiguousarray(mesh.colors, np.float32), "VEC3", 5126, 34962),
        "JOINTS_0": add(joints.astype(np.uint16), "VEC4", 5123, 34962),
        "WEIGHTS_0": add(weights.astype(np.float32), "VEC4", 5126, 34962)}
    indices = add(np.ascontiguousarray(mesh.faces, np.uint32).reshape(-1), "SCALAR", 5125,
                  34963)
    targets = [{"POSITION": add(np.ascontiguousarray(t, np.float32), "VEC3", 5126, 34962,
                                minmax=True)} for t in mesh.targets.values()]
    names = list(target_names or mesh.targets)

    # Nodes: 0 the scene root, 1 the mesh, then the bones (children of their parents).
    nodes = [{"name": name, "children": [1]}, {"name": f"{name}_mesh", "mesh": 0, "skin": 0}]
    index = {b.name: 2 + k for k, b in enumerate(bones)}
    for b in bones:
        parent = bones[[x.name for x in bones].index(b.parent)] if b.parent else None
        local = b.origin - (parent.origin if parent is not None else 0.0)
        nodes.append({"name": b.name, "translation": [float(v) for v in local]})
        if parent is None:
            nodes[0]["children"].append(index[b.name])
        else:
            nodes[index[parent.name]].setdefault("children", []).append(index[b.name])
    ibm = np.stack([np.eye(4) for _ in bones])
    for k, b in enumerate(bones):
        ibm[k, :3, 3] = -b.origin
    ibm_acc = add(np.transpose(ibm, (0, 2, 1)).reshape(len(bones), 16).astype(np.float32),
                  "MAT4", 5126)
    gltf = {
        "asset": {"version": "2.0", "generator": "emostudy standard_gltf"},
        "scene": 0, "scenes": [{"nodes": [0]}], "nodes": nodes,
        "skins": [{"joints": [index[b.name] for b in bones], "inverseBindMatrices": ibm_acc,
                   "skeleton": index[bones[0].name]}],
        "materials": [{"name": "skin", "pbrMetallicRoughness": {
            "baseColorFactor": [1, 1, 1, 1], "metallicFactor": 0.0, "roughnessFactor": 1.0}}],
        "meshes": [{"name": name, "primitives": [{"attributes": attributes,
                                                  "indices": indices, "mode": 4,
                                                  "material": 0, "targets": targets}],
                    "weights": [0.0] * len(targets), "extras": {"targetNames": names}}],
        "buffers": [{"byteLength": 0}], "bufferViews": views, "accessors": accessors}
    if vrm == "1.0":
        _add_vrm1(gltf, name, bones, index, names, expressions or {})
    elif vrm == "0.x":
        _add_vrm0(gltf, name, bones, index, names, expressions or {})
    elif vrm is not None:
        raise ValueError(f"vrm must be '1.0' or '0.x', not {vrm!r}")
    while len(blob) % 4:
        blob.append(0)
    gltf["buffers"][0]["byteLength"] = len(blob)
    js = _pad(json.dumps(gltf, separators=(",", ":")).encode(), b" ")
    out = struct.pack("<III", 0x46546C67, 2, 12 + 8 + len(js) + 8 + len(blob))
    out += struct.pack("<II", len(js), 0x4E4F534A) + js
    out += struct.pack("<II", len(blob), 0x004E4942) + bytes(blob)
    return atomic_write_bytes(path, out)


# VRM 0.x has presets for these; the others are groups with presetName "unknown".
_VRM0_PRESET = {"happy": "joy", "angry": "angry", "sad": "sorrow", "blink": "blink",
                "aa": "a"}


def _add_vrm0(gltf: dict, name: str, bones: list[Bone], index: dict, names: list[str],
              expressions: dict[str, dict[str, float]]) -> None:
    slot = {t: k for k, t in enumerate(names)}
    groups = [{"name": preset.capitalize(), "presetName": _VRM0_PRESET.get(preset, "unknown"),
               "binds": [{"mesh": 0, "index": slot[t], "weight": round(100 * float(v), 2)}
                         for t, v in binds.items() if v > 0], "isBinary": False}
              for preset, binds in expressions.items()]
    gltf["extensionsUsed"] = ["VRM"]
    gltf["extensions"] = {"VRM": {
        "specVersion": "0.0", "exporterVersion": "emostudy",
        "meta": {"title": name, "version": "1", "author": "emostudy",
                 "allowedUserName": "Everyone", "licenseName": "CC0"},
        "humanoid": {"humanBones": [{"bone": b.vrm, "node": index[b.name], "useDefaultValues":
                                     True} for b in bones if b.vrm]},
        "blendShapeMaster": {"blendShapeGroups": groups}}}


def _add_vrm1(gltf: dict, name: str, bones: list[Bone], index: dict, names: list[str],
             expressions: dict[str, dict[str, float]]) -> None:
    slot = {t: k for k, t in enumerate(names)}
    presets = {}
    for preset, binds in expressions.items():
        presets[preset] = {"morphTargetBinds": [{"node": 1, "index": slot[t],
                                                 "weight": round(float(v), 4)}
                                                for t, v in binds.items() if v > 0],
                           "isBinary": False}
    gltf["extensionsUsed"] = ["VRMC_vrm"]
    gltf["extensions"] = {"VRMC_vrm": {
        "specVersion": "1.0",
        "meta": {"name": name, "version": "1", "authors": ["emostudy"],
                 "licenseUrl": "https://vrm.dev/licenses/1.0/",
                 "avatarPermission": "everyone", "commercialUsage": "corporation",
                 "allowRedistribution": True, "modification": "allowModificationRedistribution"},
        "humanoid": {"humanBones": {b.vrm: {"node": index[b.name]} for b in bones if b.vrm}},
        "expressions": {"preset": presets}}}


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
    params = replace(params, eye_radius=params.eye_radius * 1.45,
                     head=(params.head[0] * 1.06, params.head[1] * 0.94, params.head[2]),
                     mouth_width=params.mouth_width * 1.15)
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
    bones = [Bone("Hips", np.array([0.0, -2.2, -0.2]), np.zeros(len(base)), vrm="hips"),
             Bone("Spine", np.array([0.0, -1.8, -0.2]), np.zeros(len(base)), "Hips", "spine"),
             Bone("Head", np.asarray(j["headPitch"].origin, float), None, "Spine", "head"),
             Bone("Jaw", np.asarray(j["jaw"].origin, float), j["jaw"].weights, "Head", "jaw"),
             Bone("LeftEye", np.asarray(j["eyeYaw_L"].origin, float), j["eyeYaw_L"].weights,
                  "Head", "leftEye"),
             Bone("RightEye", np.asarray(j["eyeYaw_R"].origin, float), j["eyeYaw_R"].weights,
                  "Head", "rightEye")]
    expressions = {}
    for preset, emotion in (("happy", "happiness"), ("angry", "anger"), ("sad", "sadness"),
                            ("surprised", "surprise")):
        w = prototype_weights(emotion)
        expressions[preset] = {_spell(a, spelling): float(v)
                               for a, v in zip(ARKIT_52, w, strict=True) if v > 0.05}
    expressions["blink"] = {_spell("eyeBlinkLeft", spelling): 1.0,
                            _spell("eyeBlinkRight", spelling): 1.0}
    expressions["aa"] = {_spell("jawOpen", spelling): 1.0}
    return ArkitHead(mesh, bones, expressions)


def _spell(name: str, spelling: str) -> str:
    if spelling == "pascal":
        return name[0].upper() + name[1:]
    if spelling == "suffix":
        for side, s in (("Left", "_L"), ("Right", "_R")):
            if name.endswith(side) and name not in ("mouthLeft", "mouthRight", "jawLeft",
                                                    "jawRight"):
                return name[: -len(side)] + s
    return name
