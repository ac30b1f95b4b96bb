"""Avatars as people bring them, built from our generated faces: the importer's test files.

- :func:`vroid_like`: a VRM 0.x girl as VRoid Studio exports one (facing −Z), full body;
  her face one skinned mesh of several primitives: the skin textured (UVs, a painted
  texture, no vertex colours), the irises, eye highlights and brows alpha-blended
  (``BLEND``) over the eye whites and skin, the eye lines cut out (``MASK``); VRoid's
  expression targets (``Fcl_ALL_*``, ``Fcl_BRW_*``, ``Fcl_EYE_*``, ``Fcl_MTH_*``, vowels)
  and the 52 ARKit shapes, VRM blend-shape groups bound to them.
- :func:`rpm_like`: a Ready Player Me-style woman (glb, facing +Z), full body: head,
  teeth, each eye and the body separate meshes (the eyes with a skin of their own), the
  52 ARKit shapes and Oculus' 15 visemes, textured, no jaw bone.

Both are written uncompressed; ``scripts/make_avatars.py`` compresses them as the web does
(glTF-Transform: meshopt, Draco, quantisation, WebP). The expression targets are made from
our FACS prototypes, so that a test can tell which source a key pose came from.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from emostudy.atomic import atomic_write_bytes
from stimuli_gen.characters.gltf_write import _Builder, _unit_normals, glb_bytes
from stimuli_gen.humans.arkit import ARKIT_52

__all__ = ["vroid_like", "rpm_like", "AVATARS"]

SCALE, HEAD_Y = 0.1, 1.45  # our face's units in metres, and where the head sits
HAIR = ("hair", "bun", "fringe", "ponytail")


@dataclass
class _Prim:
    faces: np.ndarray  # into the mesh's vertices
    material: int


@dataclass
class _AvatarMesh:
    name: str
    positions: np.ndarray  # V × 3, metres, world
    uv: np.ndarray  # V × 2
    prims: list[_Prim]
    joints: np.ndarray  # V × 4 bone indices
    weights: np.ndarray  # V × 4
    skin: int = 0
    targets: dict[str, np.ndarray] = field(default_factory=dict)


def _face(aid: str):
    from stimuli_gen.characters.catalog import Actor
    from stimuli_gen.characters.face import build_face
    from stimuli_gen.humans.identities import generated_params

    sex, params = generated_params(aid)
    return Actor(aid, sex, params, build_face(params))


def _targets(actor, base: np.ndarray, vroid: bool) -> dict[str, np.ndarray]:
    """The ARKit shapes baked (joints included) and, for VRoid, its expression targets."""
    from stimuli_gen.characters.catalog import prototype_weights

    def shape(w: np.ndarray) -> np.ndarray:
        return (actor.pose(w) - base).astype(np.float32)

    out = {}
    for k, a in enumerate(ARKIT_52):
        one = np.zeros(len(ARKIT_52))
        one[k] = 1.0
        out[a] = shape(one)
    if vroid:
        regions = {
            "BRW": [a.startswith("brow") for a in ARKIT_52],
            "EYE": [a.startswith(("eye", "cheekSquint")) for a in ARKIT_52],
            "MTH": [a.startswith(("mouth", "jaw", "cheekPuff")) for a in ARKIT_52],
        }
        for word, emotion in (
            ("Angry", "anger"),
            ("Joy", "happiness"),
            ("Sorrow", "sadness"),
            ("Surprised", "surprise"),
        ):
            w = prototype_weights(emotion)
            out[f"Fcl_ALL_{word}"] = shape(w)
            for part, mask in regions.items():
                out[f"Fcl_{part}_{word}"] = shape(np.where(mask, w, 0.0))
        stretch = {"mouthStretchLeft": 0.7, "mouthStretchRight": 0.7}
        vowels = {
            "A": {"jawOpen": 0.8},
            "I": stretch,
            "U": {"mouthFunnel": 0.8},
            "E": {"jawOpen": 0.4, **{k: 0.4 for k in stretch}},
            "O": {"mouthPucker": 0.8},
        }
        for vowel, pose in vowels.items():
            w = np.array([pose.get(a, 0.0) for a in ARKIT_52])
            out[f"Fcl_MTH_{vowel}"] = shape(w)
    return out


def _visemes(actor, base: np.ndarray) -> dict[str, np.ndarray]:
    """Oculus' 15 visemes, as mouth shapes through the ARKit table."""
    poses = {
        "sil": {},
        "PP": {"mouthClose": 0.6, "mouthPressLeft": 0.4, "mouthPressRight": 0.4},
        "FF": {"mouthRollLower": 0.6, "mouthUpperUpLeft": 0.2, "mouthUpperUpRight": 0.2},
        "TH": {"jawOpen": 0.15, "tongueOut": 0.4},
        "DD": {"jawOpen": 0.25},
        "kk": {"jawOpen": 0.3},
        "CH": {"mouthFunnel": 0.5, "jawOpen": 0.15},
        "SS": {"mouthStretchLeft": 0.4, "mouthStretchRight": 0.4, "jawOpen": 0.1},
        "nn": {"jawOpen": 0.2},
        "RR": {"mouthPucker": 0.4, "jawOpen": 0.15},
        "aa": {"jawOpen": 0.7},
        "E": {"jawOpen": 0.35, "mouthStretchLeft": 0.3, "mouthStretchRight": 0.3},
        "I": {"jawOpen": 0.2, "mouthStretchLeft": 0.5, "mouthStretchRight": 0.5},
        "O": {"jawOpen": 0.4, "mouthPucker": 0.6},
        "U": {"mouthFunnel": 0.7, "mouthPucker": 0.3},
    }
    return {
        f"viseme_{k}": (actor.pose(np.array([p.get(a, 0.0) for a in ARKIT_52])) - base).astype(
            np.float32
        )
        for k, p in poses.items()
    }


def _painted(colors: np.ndarray, uv: np.ndarray, size: int, seed: int) -> np.ndarray:
    """A texture painted from vertex colours at their UVs (each texel the nearest
    vertex's), with a fine grain a per-vertex sampling cannot keep."""
    from scipy.spatial import cKDTree

    g = (np.arange(size) + 0.5) / size
    grid = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    _, near = cKDTree(uv).query(grid)
    rgb = colors[near].reshape(size, size, 3)
    grain = np.random.default_rng(seed).normal(0.0, 0.02, (size, size, 1))
    rgba = np.concatenate([np.clip(rgb + grain, 0, 1), np.ones((size, size, 1))], -1)
    return (rgba * 255).round().astype(np.uint8)


def _disc(size: int, inner, outer, edge: float = 0.42) -> np.ndarray:
    """A round texture: colour ``inner`` at the centre to ``outer`` at the rim, alpha 1
    inside radius ``edge`` (of the texture's half width), fading to 0 past it."""
    g = (np.arange(size) + 0.5) / size * 2 - 1
    r = np.hypot(*np.meshgrid(g, g))[..., None]
    t = np.clip(r / edge, 0, 1)
    rgb = (1 - t) * np.asarray(inner) + t * np.asarray(outer)
    alpha = np.clip((edge + 0.06 - r) / 0.06, 0, 1)
    return (np.concatenate([rgb, alpha], -1) * 255).round().astype(np.uint8)


def _strip(size: int, rgb, taper: bool) -> np.ndarray:
    """A stroke texture (brows, eye lines): alpha 1 in the middle rows, 0 at the edges."""
    v = (np.arange(size) + 0.5) / size
    u = v[None, :]
    half = 0.38 * (1 - 0.6 * np.abs(2 * u - 1)) if taper else np.full_like(u, 0.3)
    alpha = (np.abs(v[:, None] - 0.5) < half).astype(float)
    out = np.empty((size, size, 4))
    out[..., :3], out[..., 3] = rgb, alpha
    return (out * 255).round().astype(np.uint8)


def _planar_uv(p: np.ndarray, lo=None, hi=None) -> np.ndarray:
    lo = p[:, :2].min(0) if lo is None else np.asarray(lo)
    hi = p[:, :2].max(0) if hi is None else np.asarray(hi)
    uv = (p[:, :2] - lo) / np.maximum(hi - lo, 1e-6)
    return np.c_[uv[:, 0], 1 - uv[:, 1]].astype(np.float32)


def _png(img: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG", optimize=False, compress_level=6)
    return buf.getvalue()


def _body_mesh(name: str, bones: dict[str, int], tone) -> tuple[_AvatarMesh, np.ndarray]:
    """A torso with neck, shoulders and arms, hips and legs (ellipsoids, in metres), skinned
    to the spine, neck and shoulder bones; and its texture."""
    from stimuli_gen.characters.mesh import ellipsoid, merge

    parts = {
        "neck": ellipsoid((0, HEAD_Y - 0.13, -0.01), (0.045, 0.08, 0.045), color=tone),
        "chest": ellipsoid((0, 1.22, 0), (0.16, 0.16, 0.1), color=(0.3, 0.35, 0.6)),
        "hips": ellipsoid((0, 0.95, 0), (0.15, 0.12, 0.1), color=(0.2, 0.2, 0.3)),
        "armL": ellipsoid((0.26, 1.1, 0), (0.05, 0.25, 0.05), color=tone),
        "armR": ellipsoid((-0.26, 1.1, 0), (0.05, 0.25, 0.05), color=tone),
        "legL": ellipsoid((0.08, 0.45, 0), (0.06, 0.42, 0.06), color=(0.2, 0.2, 0.3)),
        "legR": ellipsoid((-0.08, 0.45, 0), (0.06, 0.42, 0.06), color=(0.2, 0.2, 0.3)),
    }
    m = merge(parts)
    bone = np.full(m.n_vertices, bones["chest"])
    for part, b in (("neck", "neck"), ("hips", "hips"), ("legL", "hips"), ("legR", "hips"),
                    ("armL", "leftShoulder"), ("armR", "rightShoulder")):  # fmt: skip
        bone[m.groups[part]] = bones[b]
    joints = np.zeros((m.n_vertices, 4), np.uint16)
    weights = np.zeros((m.n_vertices, 4), np.float32)
    joints[:, 0], weights[:, 0] = bone, 1.0
    # An atlas: each part a tile of a 4 × 2 grid, its colour with a fine grain.
    uv = np.zeros((m.n_vertices, 2), np.float32)
    atlas = np.zeros((64, 128, 4), np.uint8)
    rng = np.random.default_rng(3)
    for k, part in enumerate(parts):
        vs = m.groups[part]
        col, row = k % 4, k // 4
        uv[vs] = (_planar_uv(m.positions[vs]) * 0.8 + 0.1 + (col, row)) / (4, 2)
        tile = np.clip(m.colors[vs[0]] + rng.normal(0, 0.02, (32, 32, 3)), 0, 1)
        atlas[row * 32 : row * 32 + 32, col * 32 : col * 32 + 32, :3] = tile * 255
    atlas[..., 3] = 255
    mesh = _AvatarMesh(
        name, m.positions.astype(np.float32), uv, [_Prim(m.faces, 0)], joints, weights
    )
    return mesh, atlas


def _bones(vroid: bool) -> list[dict]:
    """The skeleton (name, VRM humanoid name, parent, world position in metres), named as
    VRoid (``J_Bip_C_Head``) or Ready Player Me (``Head``) name it; the eyes' positions are
    filled in from the face."""
    y = HEAD_Y
    bones = [
        ("Hips", "J_Bip_C_Hips", "hips", None, (0, 0.95, 0)),
        ("Spine", "J_Bip_C_Spine", "spine", "hips", (0, 1.05, 0)),
        ("Spine2", "J_Bip_C_Chest", "chest", "spine", (0, 1.2, 0)),
        ("Neck", "J_Bip_C_Neck", "neck", "chest", (0, y - 0.2, -0.01)),
        ("Head", "J_Bip_C_Head", "head", "neck", (0, y - 0.08, -0.01)),
        ("LeftEye", "J_Adj_L_FaceEye", "leftEye", "head", None),
        ("RightEye", "J_Adj_R_FaceEye", "rightEye", "head", None),
        ("LeftShoulder", "J_Bip_L_Shoulder", "leftShoulder", "chest", (0.1, 1.32, 0)),
        ("RightShoulder", "J_Bip_R_Shoulder", "rightShoulder", "chest", (-0.1, 1.32, 0)),
    ]
    name = {vrm: (v if vroid else r) for r, v, vrm, _, _ in bones}
    return [
        {"name": name[vrm], "vrm": vrm, "parent": name[p] if p else None, "at": at}
        for _, _, vrm, p, at in bones
    ]


def _build(aid: str, kind: str) -> dict[str, Any]:
    """The avatar's meshes, materials, images and skeleton (world space, +Z facing)."""
    actor = _face(aid)
    m = actor.mesh
    base = actor.pose(np.zeros(len(ARKIT_52))).astype(np.float64)
    to_world = np.array([SCALE, SCALE, SCALE])
    pos = (base * to_world + (0, HEAD_Y, 0)).astype(np.float32)
    vroid = kind == "vroid"
    deltas = _targets(actor, base, vroid)
    if not vroid:
        deltas = {a: deltas[a] for a in ARKIT_52} | _visemes(actor, base)
    deltas = {k: (v * SCALE).astype(np.float32) for k, v in deltas.items()}
    g = m.groups
    bones = _bones(vroid)
    eye_at = {s: m.joints[f"eyeYaw_{s}"].origin * SCALE + (0, HEAD_Y, 0) for s in "LR"}
    bones[5]["at"], bones[6]["at"] = tuple(eye_at["L"]), tuple(eye_at["R"])
    bone_of = {b["vrm"]: k for k, b in enumerate(bones)}
    materials: list[dict] = []
    images: list[np.ndarray] = []

    def material(name: str, image: np.ndarray, mode: str = "OPAQUE") -> int:
        images.append(image)
        mat: dict[str, Any] = {
            "name": name,
            "pbrMetallicRoughness": {
                "baseColorTexture": {"index": len(images) - 1},
                "metallicFactor": 0.0,
                "roughnessFactor": 0.9,
            },
        }
        if mode != "OPAQUE":
            mat["alphaMode"] = mode
        if mode == "MASK":
            mat["alphaCutoff"] = 0.5
        if vroid:
            mat["doubleSided"] = mode != "OPAQUE"
        materials.append(mat)
        return len(materials) - 1

    def faces_of(*groups: str) -> np.ndarray:
        vs = np.zeros(m.n_vertices, bool)
        for k in groups:
            vs[g[k]] = True
        return m.faces[vs[m.faces].all(1)]

    uv = _planar_uv(pos)
    eyes = ("eye_L", "eye_R")
    skin_groups = [k for k in g if k not in (*eyes, "brow_L", "brow_R", *HAIR, "teeth")]
    skin_vs = np.concatenate([g[k] for k in skin_groups])
    skin_img = _painted(m.colors[skin_vs], uv[skin_vs], 256, 1)
    prims = [_Prim(faces_of(*skin_groups), material("Face_Skin", skin_img))]
    r = actor.params.eye_radius * SCALE
    iris_colour, white = (0.32, 0.2, 0.5), (0.97, 0.96, 0.95)
    if vroid:  # white eyeballs; the irises are decals in front (below)
        eye_img = _disc(16, white, white, 1.5)
    else:  # the iris painted on the eyeball (each eye its own UVs about its centre)
        for s in "LR":
            vs = g[f"eye_{s}"]
            uv[vs] = _planar_uv(pos[vs], eye_at[s][:2] - r, eye_at[s][:2] + r)
        eye_img = _disc(64, (0.05, 0.03, 0.03), iris_colour, 0.5)
        eye_img[..., :3] = np.where(eye_img[..., 3:] > 127, eye_img[..., :3], 247)
        eye_img[..., 3] = 255
    prims.append(_Prim(faces_of(*eyes), material("EyeWhite", eye_img)))
    brow_img = _strip(64, (0.3, 0.18, 0.12), taper=True)
    brows = faces_of("brow_L", "brow_R")
    for s in "LR":
        vs = g[f"brow_{s}"]
        uv[vs] = _planar_uv(pos[vs])
    prims.append(_Prim(brows, material("Brows", brow_img, "BLEND" if vroid else "OPAQUE")))
    hair = [k for k in HAIR if k in g]
    hair_vs = np.concatenate([g[k] for k in hair])
    hair_img = _painted(m.colors[hair_vs], uv[hair_vs], 128, 2)
    prims.append(_Prim(faces_of(*hair), material("Hair", hair_img)))
    prims.append(_Prim(faces_of("teeth"), material("Teeth", _disc(16, (1, 1, 1), (0.9,) * 3, 1.5))))
    # Highlights (VRoid) / eye lines: extra quads in front of the face.
    extra_pos: list[np.ndarray] = []
    extra_uv: list[tuple[int, int]] = []
    extra_faces: list[list[list[int]]] = []
    n0 = m.n_vertices

    def quad(centre, w, h, z) -> None:
        c = np.asarray(centre)
        k = n0 + 4 * len(extra_faces)
        extra_pos.extend(c + d for d in ((-w, -h, z), (w, -h, z), (w, h, z), (-w, h, z)))
        extra_uv.extend(((0, 1), (1, 1), (1, 0), (0, 0)))
        extra_faces.append([[k, k + 1, k + 2], [k, k + 2, k + 3]])

    for s in "LR":
        quad(eye_at[s], 0.55 * r, 0.55 * r, 1.0 * r)  # an iris
    for s in "LR":
        quad(eye_at[s] + (0.2 * r, 0.22 * r, 0.0), 0.14 * r, 0.14 * r, 1.04 * r)  # a highlight
    for s in "LR":
        lid = pos[g[f"lidUpper_{s}"]]
        top = lid[lid[:, 2] > np.percentile(lid[:, 2], 60)]
        quad((top[:, 0].mean(), eye_at[s][1] + 0.75 * r, top[:, 2].max()), 1.1 * r, 0.12 * r, 0.002)
    irises, hl, lines = (np.asarray(extra_faces[k : k + 2]).reshape(-1, 3) for k in (0, 2, 4))
    pos = np.vstack([pos, np.asarray(extra_pos, np.float32)])
    uv = np.vstack([uv, np.asarray(extra_uv, np.float32)])
    deltas = {
        k: np.vstack([v, np.zeros((len(extra_pos), 3), np.float32)]) for k, v in deltas.items()
    }
    if vroid:
        iris_img = _disc(64, (0.05, 0.03, 0.03), iris_colour, 0.9)
        prims.append(_Prim(irises, material("EyeIris", iris_img, "BLEND")))
        prims.append(
            _Prim(hl, material("EyeHighlight", _disc(32, (1, 1, 1), (1, 1, 1), 0.4), "BLEND"))
        )
        prims.append(
            _Prim(lines, material("EyeLine", _strip(32, (0.1, 0.06, 0.06), False), "MASK"))
        )
    # Skin: the head bone, the eyes their bones (eyes in their own mesh for RPM).
    nv = len(pos)
    joints = np.zeros((nv, 4), np.uint16)
    weights = np.zeros((nv, 4), np.float32)
    joints[:, 0], weights[:, 0] = bone_of["head"], 1.0
    for s, bname in (("L", "leftEye"), ("R", "rightEye")):
        joints[g[f"eye_{s}"], 0] = bone_of[bname]
    for k in (0, 1):  # the iris and highlight quads follow their eye
        at = n0 + 8 * k
        joints[at : at + 8, 0] = [bone_of["leftEye"]] * 4 + [bone_of["rightEye"]] * 4
    tone = tuple(float(v) for v in m.colors[g["skin"]].mean(0))
    body, atlas = _body_mesh("Body", bone_of, tone)
    body.prims[0].material = material("Body", atlas)
    meshes = []
    if vroid:
        meshes.append(_AvatarMesh("Face", pos, uv, prims, joints, weights, 0, deltas))
    else:
        head_prims = [
            p
            for p in prims
            if materials[p.material]["name"] not in ("EyeWhite", "EyeIris", "Teeth")
        ]
        meshes.append(_AvatarMesh("Wolf3D_Head", pos, uv, head_prims, joints, weights, 0, deltas))
        named = {materials[p.material]["name"]: p for p in prims}
        meshes.append(
            _AvatarMesh("Wolf3D_Teeth", pos, uv, [named["Teeth"]], joints, weights, 0, deltas)
        )
        for s, full in (("L", "Left"), ("R", "Right")):
            side = np.zeros(nv, bool)
            side[g[f"eye_{s}"]] = True
            eyeball = named["EyeWhite"]
            ps = [_Prim(eyeball.faces[side[eyeball.faces].all(1)], eyeball.material)]
            eyes_w = np.zeros((nv, 4), np.float32)
            eyes_w[:, 0] = 1.0
            eyes_j = np.zeros((nv, 4), np.uint16)
            looks = {a: deltas[a] for a in ARKIT_52 if a.startswith("eye")}
            skin = 1 if s == "L" else 2
            meshes.append(_AvatarMesh(f"Eye{full}", pos, uv, ps, eyes_j, eyes_w, skin, looks))
    meshes.append(body)
    return {"meshes": meshes, "materials": materials, "images": images, "bones": bones,
            "kind": kind}  # fmt: skip


def _vrm0(avatar: dict, node_of: dict[str, int], slots: dict[str, int]) -> dict:
    """VRM 0.x: the humanoid, blend-shape groups bound to the face's targets (as VRoid
    binds them), and MToon material properties."""

    def bind(*names: str) -> list[dict]:
        return [{"mesh": 0, "index": slots[t], "weight": 100} for t in names]

    groups = [
        ("Neutral", "neutral", []),
        ("A", "a", bind("Fcl_MTH_A")),
        ("I", "i", bind("Fcl_MTH_I")),
        ("U", "u", bind("Fcl_MTH_U")),
        ("E", "e", bind("Fcl_MTH_E")),
        ("O", "o", bind("Fcl_MTH_O")),
        ("Blink", "blink", bind("eyeBlinkLeft", "eyeBlinkRight")),
        ("Joy", "joy", bind("Fcl_ALL_Joy")),
        ("Angry", "angry", bind("Fcl_ALL_Angry")),
        ("Sorrow", "sorrow", bind("Fcl_ALL_Sorrow")),
        ("Surprised", "unknown", bind("Fcl_ALL_Surprised")),
    ]
    mtoon = [
        {
            "name": mat["name"],
            "shader": "VRM/MToon",
            "renderQueue": 3000 if mat.get("alphaMode") == "BLEND" else 2000,
            "floatProperties": {"_ShadeToony": 0.9, "_ShadeShift": 0.0, "_OutlineWidth": 0.08},
            "vectorProperties": {"_ShadeColor": [0.8, 0.68, 0.7, 1], "_Color": [1, 1, 1, 1]},
            "textureProperties": {
                "_MainTex": mat["pbrMetallicRoughness"]["baseColorTexture"]["index"]
            },
            "keywordMap": {},
            "tagMap": {},
        }
        for mat in avatar["materials"]
    ]
    return {
        "exporterVersion": "VRoid Studio-like (emostudy avatars)",
        "specVersion": "0.0",
        "meta": {
            "title": "vroid_like",
            "author": "emostudy",
            "licenseName": "CC0",
            "allowedUserName": "Everyone",
        },  # fmt: skip
        "humanoid": {
            "humanBones": [
                {"bone": b["vrm"], "node": node_of[b["name"]], "useDefaultValues": True}
                for b in avatar["bones"]
            ]
        },
        "blendShapeMaster": {
            "blendShapeGroups": [
                {"name": n, "presetName": p, "binds": bs, "materialValues": [], "isBinary": False}
                for n, p, bs in groups
            ]
        },
        "materialProperties": mtoon,
    }


def _write(avatar: dict, path: Path, vrm0: bool) -> Path:
    """The avatar as binary glTF (``.vrm`` with the VRM 0.x extension, facing −Z)."""
    turn = np.diag([-1.0, 1.0, -1.0]) if vrm0 else np.eye(3)
    b = _Builder()
    bones = avatar["bones"]
    at = {bn["name"]: turn @ np.asarray(bn["at"], float) for bn in bones}
    nodes: list[dict[str, Any]] = []
    node_of: dict[str, int] = {}
    for bn in bones:
        node_of[bn["name"]] = len(nodes)
        parent = bn["parent"]
        local = at[bn["name"]] - (at[parent] if parent else 0.0)
        nodes.append({"name": bn["name"], "translation": [float(v) for v in local]})
        if parent:
            nodes[node_of[parent]].setdefault("children", []).append(node_of[bn["name"]])
    skins = []
    own = sorted({am.skin for am in avatar["meshes"]})  # RPM's eyes have skins of their own
    eyes = [bn["name"] for bn in bones if bn["vrm"] in ("leftEye", "rightEye")]
    for joints in ([[bn["name"] for bn in bones], eyes[:1], eyes[1:]][k] for k in own):
        ibm = np.tile(np.eye(4, dtype=np.float32), (len(joints), 1, 1))
        for i, name in enumerate(joints):
            ibm[i, :3, 3] = -at[name]
        acc = b.accessor(np.ascontiguousarray(np.transpose(ibm, (0, 2, 1)).reshape(-1, 16)),
                         "MAT4", target=None)  # fmt: skip
        skins.append({"joints": [node_of[j] for j in joints], "inverseBindMatrices": acc})
    meshes, roots = [], [node_of[bones[0]["name"]]]
    slots: dict[str, int] = {}
    for k, am in enumerate(avatar["meshes"]):
        used = np.unique(np.concatenate([p.faces.reshape(-1) for p in am.prims]))
        new = np.full(len(am.positions), -1, np.int64)
        new[used] = np.arange(len(used))
        pos = (am.positions[used].astype(np.float64) @ turn.T).astype(np.float32)
        faces_all = np.concatenate([new[p.faces] for p in am.prims])
        attributes = {
            "POSITION": b.accessor(pos, "VEC3", minmax=True),
            "NORMAL": b.accessor(_unit_normals(pos, faces_all), "VEC3"),
            "TEXCOORD_0": b.accessor(np.ascontiguousarray(am.uv[used], np.float32), "VEC2"),
            "JOINTS_0": b.accessor(np.ascontiguousarray(am.joints[used], np.uint16), "VEC4"),
            "WEIGHTS_0": b.accessor(np.ascontiguousarray(am.weights[used], np.float32), "VEC4"),
        }
        targets = [
            {"POSITION": b.sparse((d[used].astype(np.float64) @ turn.T).astype(np.float32))}
            for d in am.targets.values()
        ]
        if k == 0:
            slots = {name: i for i, name in enumerate(am.targets)}
        prims = []
        for p in am.prims:
            prim: dict[str, Any] = {
                "attributes": attributes,
                "indices": b.accessor(
                    np.ascontiguousarray(new[p.faces].reshape(-1), np.uint32),
                    "SCALAR",
                    target=34963,
                ),  # fmt: skip
                "material": p.material,
            }
            if targets:
                prim["targets"] = targets
            prims.append(prim)
        mesh: dict[str, Any] = {"name": am.name, "primitives": prims}
        if targets:
            mesh["weights"] = [0.0] * len(targets)
            mesh["extras"] = {"targetNames": list(am.targets)}
        meshes.append(mesh)
        roots.append(len(nodes))
        nodes.append({"name": am.name, "mesh": k, "skin": am.skin})
    images = [
        {"bufferView": b.view(_png(img)), "mimeType": "image/png"} for img in avatar["images"]
    ]
    gltf: dict[str, Any] = {
        "asset": {"version": "2.0", "generator": f"{avatar['kind']}_like (emostudy avatars)"},
        "scene": 0,
        "scenes": [{"nodes": roots}],
        "nodes": nodes,
        "meshes": meshes,
        "skins": skins,
        "materials": avatar["materials"],
        "images": images,
        "samplers": [{"magFilter": 9729, "minFilter": 9987, "wrapS": 10497, "wrapT": 10497}],
        "textures": [{"source": i, "sampler": 0} for i in range(len(images))],
        "buffers": [{"byteLength": 0}],
        "bufferViews": b.views,
        "accessors": b.accessors,
    }
    if vrm0:
        gltf["extensionsUsed"] = ["VRM"]
        gltf["extensions"] = {"VRM": _vrm0(avatar, node_of, slots)}
    return atomic_write_bytes(path, glb_bytes(gltf, bytes(b.blob)))


def vroid_like(path: str | Path, aid: str = "44") -> Path:
    """A VRoid Studio-like VRM 0.x avatar at ``path`` (see the module docstring)."""
    return _write(_build(aid, "vroid"), Path(path), vrm0=True)


def rpm_like(path: str | Path, aid: str = "46") -> Path:
    """A Ready Player Me-like glb avatar at ``path`` (see the module docstring)."""
    return _write(_build(aid, "rpm"), Path(path), vrm0=False)


AVATARS = {"vroid_like": (vroid_like, "vrm"), "rpm_like": (rpm_like, "glb")}


# How the web compresses avatars, as glTF-Transform's commands (Ready Player Me serves
# meshopt + WebP; Draco is Blender's and three.js examples' other choice).
COMPRESSIONS = {
    "meshopt": [["optimize", "--compress", "meshopt", "--texture-compress", "webp",
                 "--simplify", "false"]],
    "draco": [["webp"], ["draco"]],
    "quantize": [["quantize"]],
}  # fmt: skip


def web_compressed(src: Path, out: Path, how: str, cli: Path) -> Path:
    """``src`` compressed the web's way ``how`` (:data:`COMPRESSIONS`) by glTF-Transform's
    command line ``cli`` (``node_modules/@gltf-transform/cli/bin/cli.js``)."""
    import shutil
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        now = Path(tmp) / f"0{src.suffix}"
        shutil.copyfile(src, now)
        for k, step in enumerate(COMPRESSIONS[how]):
            nxt = Path(tmp) / f"{k + 1}.glb"
            subprocess.run(
                ["node", str(cli), step[0], str(now), str(nxt), *step[1:]],
                check=True,
                capture_output=True,
                timeout=300,
            )
            now = nxt
        shutil.copyfile(now, out)
    return out
