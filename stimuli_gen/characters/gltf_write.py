"""Our meshes as glTF 2.0 binary (.glb): one mesh, one primitive with POSITION, NORMAL,
COLOR_0 and uint32 indices; each morph target a sparse POSITION accessor; the joints a skin
(see :mod:`stimuli_gen.characters.gltf`, which reads them back bit for bit)."""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from emostudy.atomic import atomic_write_bytes
from stimuli_gen.characters.gltf import GltfError
from stimuli_gen.characters.mesh import Mesh, vertex_normals

__all__ = ["save_glb", "glb_bytes", "Bone", "skin_of"]


class _Builder:
    def __init__(self) -> None:
        self.blob = bytearray()
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def view(self, data: bytes, target: int | None = None) -> int:
        while len(self.blob) % 4:
            self.blob.append(0)
        view = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": len(data)}
        if target:
            view["target"] = target
        self.blob += data
        self.views.append(view)
        return len(self.views) - 1

    def accessor(
        self, array: np.ndarray, kind: str, target: int | None = 34962, minmax: bool = False
    ) -> int:
        comp = {np.dtype(np.float32): 5126, np.dtype(np.uint32): 5125, np.dtype(np.uint16): 5123}[
            array.dtype
        ]
        acc = {
            "bufferView": self.view(np.ascontiguousarray(array).tobytes(), target),
            "componentType": comp,
            "count": int(array.shape[0]),
            "type": kind,
        }
        if minmax:
            acc["min"] = array.min(axis=0).tolist()
            acc["max"] = array.max(axis=0).tolist()
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def sparse(self, delta: np.ndarray) -> int:
        rows = np.flatnonzero(np.any(delta != 0, axis=1)).astype(np.uint32)
        acc = {
            "componentType": 5126,
            "count": int(delta.shape[0]),
            "type": "VEC3",
            "min": delta.min(axis=0).tolist(),
            "max": delta.max(axis=0).tolist(),
        }
        if len(rows):
            acc["sparse"] = {
                "count": int(len(rows)),
                "indices": {"bufferView": self.view(rows.tobytes()), "componentType": 5125},
                "values": {
                    "bufferView": self.view(
                        np.ascontiguousarray(delta[rows], dtype=np.float32).tobytes()
                    )
                },
            }
        else:
            acc["min"] = acc["max"] = [0.0, 0.0, 0.0]
        self.accessors.append(acc)
        return len(self.accessors) - 1


@dataclass
class Bone:
    """A skin joint as written: its rest position, the vertices' weights on it (``None``:
    what the other bones leave, the root), its parent and, for VRM, its humanoid name."""

    name: str
    origin: np.ndarray
    weights: np.ndarray | None = None
    parent: str | None = None
    vrm: str | None = None


# Our joints → the bone that carries them (two eye rotations turn one eyeball; the three
# head rotations, one head); a joint not named here is its own bone.
_BONE_OF = {
    "eyeYaw_L": "eye_L",
    "eyePitch_L": "eye_L",
    "eyeYaw_R": "eye_R",
    "eyePitch_R": "eye_R",
    "headPitch": "head",
    "headYaw": "head",
    "headRoll": "head",
}


def skin_of(mesh: Mesh) -> tuple[list[Bone], dict]:
    """Our joints as bones (a root that every vertex follows, the others its children) and
    what ``extras.joints`` keeps to read them back exactly: each joint's bone, pivot, axis
    and whether the whole mesh follows it."""
    if not mesh.joints:
        return [], {}
    meta: dict[str, dict[str, Any]] = {}
    bones: dict[str, Bone] = {}
    for jname, j in mesh.joints.items():
        everywhere = bool(np.all(j.weights == 1.0))
        bname = _BONE_OF.get(jname, jname)
        meta[jname] = {
            "bone": bname,
            "origin": [float(v) for v in j.origin],
            "axis": [float(v) for v in j.axis],
            "all": everywhere,
        }
        if bname in bones:
            other = bones[bname]
            same = (other.weights is None) == everywhere and (
                everywhere
                or (other.weights is not None and np.array_equal(other.weights, j.weights))
            )
            if not same or not np.array_equal(other.origin, j.origin):
                raise GltfError(f"joints of bone {bname!r} differ in pivot or weights")
            continue
        bones[bname] = Bone(
            bname,
            np.asarray(j.origin, dtype=np.float64),
            None if everywhere else np.asarray(j.weights, dtype=np.float32),
        )
    roots = [b for b in bones.values() if b.weights is None]
    if len(roots) > 1:
        raise GltfError(f"more than one bone moves every vertex: {[b.name for b in roots]}")
    root = roots[0] if roots else Bone("root", np.zeros(3))
    children = [b for b in bones.values() if b is not root]
    for b in children:
        b.parent = root.name
    return [root, *children], meta


def save_glb(
    mesh: Mesh,
    path: str | Path,
    name: str,
    bones: list[Bone] | None = None,
    extend=None,
    generator: str = "emostudy.stimuli_gen",
) -> Path:
    """Write ``mesh`` as a .glb (atomically), its joints as a skin (:func:`skin_of`), or the
    skin of ``bones``; ``extend(gltf, node_of_bone, add)`` may add to the JSON (VRM, an
    animation), ``add(array, type)`` storing a float array as an accessor."""
    b = _Builder()
    pos = np.ascontiguousarray(mesh.positions, dtype=np.float32)
    n = len(pos)
    attributes = {
        "POSITION": b.accessor(pos, "VEC3", minmax=True),
        "NORMAL": b.accessor(_unit_normals(pos, mesh.faces), "VEC3"),
        "COLOR_0": b.accessor(np.ascontiguousarray(mesh.colors, np.float32), "VEC3"),
    }
    meta: dict = {}
    if bones is None:
        bones, meta = skin_of(mesh)
    if bones:
        attributes["JOINTS_0"], attributes["WEIGHTS_0"] = _skin_attributes(b, bones, n)
    indices = b.accessor(
        np.ascontiguousarray(mesh.faces, np.uint32).reshape(-1), "SCALAR", target=34963
    )
    targets = [
        {"POSITION": b.sparse(np.asarray(t, dtype=np.float32))} for t in mesh.targets.values()
    ]
    groups = {k: [int(v[0]), int(len(v))] for k, v in mesh.groups.items()}
    for k, v in mesh.groups.items():
        if not np.array_equal(v, np.arange(v[0], v[0] + len(v))):
            raise GltfError(f"group {k!r} is not a contiguous vertex range")
    primitive: dict[str, Any] = {
        "attributes": attributes,
        "indices": indices,
        "mode": 4,
        "material": 0,
    }
    if targets:
        primitive["targets"] = targets
    extras: dict[str, Any] = {"targetNames": list(mesh.targets)}
    if meta:
        extras["joints"] = meta
    if groups:
        extras["groups"] = groups
    # Nodes: 0 the mesh, then the bones; both the mesh and the root bone are scene roots
    # (a skinned mesh ignores its parents' transforms, so it has none).
    nodes: list[dict[str, Any]] = [{"name": name, "mesh": 0}]
    node_of = {bone.name: 1 + k for k, bone in enumerate(bones)}
    roots = [0]
    by_name = {bone.name: bone for bone in bones}
    for bone in bones:
        parent = by_name[bone.parent] if bone.parent else None
        local = np.asarray(bone.origin, dtype=np.float64) - (
            parent.origin if parent is not None else 0.0
        )
        node: dict[str, Any] = {"name": bone.name}
        if np.any(local):
            node["translation"] = [float(v) for v in local]
        nodes.append(node)
        if parent is None:
            roots.append(node_of[bone.name])
        else:
            nodes[node_of[parent.name]].setdefault("children", []).append(node_of[bone.name])
    gltf: dict[str, Any] = {
        "asset": {"version": "2.0", "generator": generator},
        "scene": 0,
        "scenes": [{"nodes": roots}],
        "nodes": nodes,
        "materials": [
            {
                "name": "toon",
                "pbrMetallicRoughness": {
                    "baseColorFactor": [1, 1, 1, 1],
                    "metallicFactor": 0.0,
                    "roughnessFactor": 1.0,
                },
            }
        ],
        "meshes": [{"name": name, "primitives": [primitive], "extras": extras}],
        "buffers": [{"byteLength": 0}],
        "bufferViews": b.views,
        "accessors": b.accessors,
    }
    if targets:
        gltf["meshes"][0]["weights"] = [0.0] * len(targets)
    if bones:
        ibm = np.tile(np.eye(4, dtype=np.float32), (len(bones), 1, 1))
        for i, bone in enumerate(bones):
            ibm[i, :3, 3] = -np.asarray(bone.origin, dtype=np.float32)
        nodes[0]["skin"] = 0
        gltf["skins"] = [
            {
                "joints": [node_of[bone.name] for bone in bones],
                "skeleton": node_of[bones[0].name],
                "inverseBindMatrices": b.accessor(
                    np.ascontiguousarray(np.transpose(ibm, (0, 2, 1)).reshape(len(bones), 16)),
                    "MAT4",
                    target=None,
                ),
            }
        ]
    if extend is not None:
        extend(
            gltf,
            node_of,
            lambda a, kind: b.accessor(
                np.ascontiguousarray(a, dtype=np.float32), kind, target=None, minmax=True
            ),
        )
    return atomic_write_bytes(path, glb_bytes(gltf, bytes(b.blob)))


def glb_bytes(gltf: dict, blob: bytes) -> bytes:
    """Binary glTF: the header, the JSON chunk and the BIN chunk (``blob``, buffer 0)."""
    gltf["buffers"][0]["byteLength"] = len(blob)
    js = json.dumps(gltf, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)
    bin_ = blob + b"\0" * (-len(blob) % 4)
    out = struct.pack("<III", 0x46546C67, 2, 12 + 8 + len(js) + 8 + len(bin_))
    out += struct.pack("<II", len(js), 0x4E4F534A) + js
    out += struct.pack("<II", len(bin_), 0x004E4942) + bin_
    return out


def _unit_normals(pos: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Vertex normals, +z for a vertex no triangle gives one (glTF wants unit length;
    foreign meshes have such vertices)."""
    n = vertex_normals(pos, faces)
    n[~np.any(n != 0, axis=1)] = (0.0, 0.0, 1.0)
    return n


def _skin_attributes(b: _Builder, bones: list[Bone], n: int) -> tuple[int, int]:
    """JOINTS_0 and WEIGHTS_0: each vertex's own bones' weights (exact, first), the root
    bone the rest."""
    root = next(k for k, bone in enumerate(bones) if bone.weights is None)
    w = np.zeros((n, len(bones)), dtype=np.float32)
    for k, bone in enumerate(bones):
        if bone.weights is not None:
            w[:, k] = bone.weights
    own = w.sum(1, dtype=np.float64)
    if own.max() > 1.0 + 1e-6:
        raise GltfError(
            f"vertex {int(own.argmax())} has bone weights summing to {own.max():.3f} (at most 1)"
        )
    if (w > 0).sum(1).max() > 3:
        raise GltfError("a vertex follows more than three bones besides the root")
    w[:, root] = np.float32(1.0) - w.sum(1)
    joints = np.zeros((n, 4), dtype=np.uint16)
    weights = np.zeros((n, 4), dtype=np.float32)
    # Own bones (weight > 0) first, then the root; unused slots are joint 0 with weight 0.
    key = np.where(w > 0, 0, 2)
    key[:, root] = np.where(w[:, root] > 0, 1, 2)
    order = np.argsort(key, axis=1, kind="stable")[:, :4]
    rows = np.arange(n)
    for c in range(order.shape[1]):  # fewer than four bones: fewer slots to fill
        bone_at = order[:, c]
        used = key[rows, bone_at] < 2
        joints[used, c] = bone_at[used]
        weights[used, c] = w[rows, bone_at][used]
    return b.accessor(joints, "VEC4"), b.accessor(weights, "VEC4")
