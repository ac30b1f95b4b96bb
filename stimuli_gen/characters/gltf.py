"""glTF 2.0 binary (.glb) for our meshes, and a reader for foreign characters.

Ours: one mesh, one primitive with POSITION, NORMAL, COLOR_0 and uint32 indices; each morph
target a sparse POSITION accessor, named in ``mesh.extras.targetNames``; each joint's
per-vertex weights an application-specific attribute ``_W_<JOINT>`` with its pivot and axis
in ``mesh.extras.joints``; vertex groups in ``mesh.extras.groups``. Saving then loading gives
the same arrays, bit for bit.

Foreign files (e.g. three.js' RobotExpressive): every mesh node, placed by its world
transform, base colours from the materials, morph targets by name (``extras.targetNames`` of
the mesh); skins are not evaluated (the bind pose is what is drawn).
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np

from emostudy.atomic import atomic_write_bytes
from emostudy.errors import InputError
from stimuli_gen.characters.mesh import Joint, Mesh, vertex_normals

__all__ = ["save_glb", "load_glb", "GltfError"]

_COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32,
              5126: np.float32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


class GltfError(InputError):
    """A glTF file this reader cannot use."""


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

    def accessor(self, array: np.ndarray, kind: str, target: int | None = 34962,
                 minmax: bool = False) -> int:
        comp = {np.dtype(np.float32): 5126, np.dtype(np.uint32): 5125}[array.dtype]
        acc = {"bufferView": self.view(np.ascontiguousarray(array).tobytes(), target),
               "componentType": comp, "count": int(array.shape[0]), "type": kind}
        if minmax:
            acc["min"] = array.min(axis=0).tolist()
            acc["max"] = array.max(axis=0).tolist()
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def sparse(self, delta: np.ndarray) -> int:
        rows = np.flatnonzero(np.any(delta != 0, axis=1)).astype(np.uint32)
        acc = {"componentType": 5126, "count": int(delta.shape[0]), "type": "VEC3",
               "min": delta.min(axis=0).tolist(), "max": delta.max(axis=0).tolist()}
        if len(rows):
            acc["sparse"] = {"count": int(len(rows)),
                             "indices": {"bufferView": self.view(rows.tobytes()),
                                         "componentType": 5125},
                             "values": {"bufferView": self.view(
                                 np.ascontiguousarray(delta[rows], dtype=np.float32).tobytes())}}
        else:
            acc["min"] = acc["max"] = [0.0, 0.0, 0.0]
        self.accessors.append(acc)
        return len(self.accessors) - 1


def save_glb(mesh: Mesh, path: str | Path, name: str) -> Path:
    """Write ``mesh`` as a .glb (atomically)."""
    b = _Builder()
    pos = np.ascontiguousarray(mesh.positions, dtype=np.float32)
    attributes = {"POSITION": b.accessor(pos, "VEC3", minmax=True),
                  "NORMAL": b.accessor(vertex_normals(pos, mesh.faces), "VEC3"),
                  "COLOR_0": b.accessor(np.ascontiguousarray(mesh.colors, np.float32), "VEC3")}
    joints_meta = {}
    for jname, j in mesh.joints.items():
        attributes[f"_W_{jname.upper()}"] = b.accessor(
            np.ascontiguousarray(j.weights, dtype=np.float32), "SCALAR")
        joints_meta[jname] = {"origin": [float(v) for v in j.origin],
                              "axis": [float(v) for v in j.axis]}
    indices = b.accessor(np.ascontiguousarray(mesh.faces, np.uint32).reshape(-1), "SCALAR",
                         target=34963)
    targets = [{"POSITION": b.sparse(np.asarray(t, dtype=np.float32))}
               for t in mesh.targets.values()]
    groups = {k: [int(v[0]), int(len(v))] for k, v in mesh.groups.items()}
    for k, v in mesh.groups.items():
        if not np.array_equal(v, np.arange(v[0], v[0] + len(v))):
            raise GltfError(f"group {k!r} is not a contiguous vertex range")
    primitive = {"attributes": attributes, "indices": indices, "mode": 4, "material": 0}
    if targets:
        primitive["targets"] = targets
    gltf = {
        "asset": {"version": "2.0", "generator": "emostudy.stimuli_gen"},
        "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0, "name": name}],
        "materials": [{"name": "toon", "pbrMetallicRoughness": {
            "baseColorFactor": [1, 1, 1, 1], "metallicFactor": 0.0, "roughnessFactor": 1.0}}],
        "meshes": [{"name": name, "primitives": [primitive],
                    "weights": [0.0] * len(targets),
                    "extras": {"targetNames": list(mesh.targets), "joints": joints_meta,
                               "groups": groups}}],
        "buffers": [{"byteLength": len(b.blob)}], "bufferViews": b.views,
        "accessors": b.accessors}
    if not targets:
        del gltf["meshes"][0]["weights"]
    js = json.dumps(gltf, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)
    bin_ = bytes(b.blob) + b"\0" * (-len(b.blob) % 4)
    out = struct.pack("<III", 0x46546C67, 2, 12 + 8 + len(js) + 8 + len(bin_))
    out += struct.pack("<II", len(js), 0x4E4F534A) + js
    out += struct.pack("<II", len(bin_), 0x004E4942) + bin_
    return atomic_write_bytes(path, out)


def _read_glb(path: Path) -> tuple[dict, bytes]:
    data = path.read_bytes()
    if len(data) < 20 or data[:4] != b"glTF":
        raise GltfError(f"{path}: not a binary glTF (.glb)")
    _, version, _ = struct.unpack_from("<III", data, 0)
    if version != 2:
        raise GltfError(f"{path}: glTF version {version}, need 2")
    off, gltf, blob = 12, None, b""
    while off + 8 <= len(data):
        length, kind = struct.unpack_from("<II", data, off)
        chunk = data[off + 8: off + 8 + length]
        if kind == 0x4E4F534A:
            gltf = json.loads(chunk)
        elif kind == 0x004E4942:
            blob = chunk
        off += 8 + length
    if gltf is None:
        raise GltfError(f"{path}: no JSON chunk")
    return gltf, blob


def _accessor(gltf: dict, blob: bytes, index: int) -> np.ndarray:
    acc = gltf["accessors"][index]
    dtype = np.dtype(_COMPONENT[acc["componentType"]])
    width = _WIDTH[acc["type"]]
    count = acc["count"]
    if "bufferView" in acc:
        view = gltf["bufferViews"][acc["bufferView"]]
        start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        stride = view.get("byteStride", dtype.itemsize * width)
        raw = np.frombuffer(blob, dtype=np.uint8, count=stride * (count - 1)
                            + dtype.itemsize * width, offset=start)
        rows = np.lib.stride_tricks.as_strided(raw, (count, dtype.itemsize * width),
                                               (stride, 1))
        out = np.ascontiguousarray(rows).view(dtype).reshape(count, width).copy()
    else:
        out = np.zeros((count, width), dtype=dtype)
    if "sparse" in acc:
        sp = acc["sparse"]
        iv = gltf["bufferViews"][sp["indices"]["bufferView"]]
        idx = np.frombuffer(blob, dtype=_COMPONENT[sp["indices"]["componentType"]],
                            count=sp["count"], offset=iv.get("byteOffset", 0)
                            + sp["indices"].get("byteOffset", 0))
        vv = gltf["bufferViews"][sp["values"]["bufferView"]]
        vals = np.frombuffer(blob, dtype=dtype, count=sp["count"] * width,
                             offset=vv.get("byteOffset", 0) + sp["values"].get("byteOffset", 0))
        out[idx.astype(np.int64)] = vals.reshape(-1, width)
    if acc.get("normalized") and dtype.kind in "ui":
        out = out.astype(np.float32) / np.iinfo(dtype).max
    return out


def _node_matrix(node: dict) -> np.ndarray:
    if "matrix" in node:
        return np.array(node["matrix"], dtype=np.float64).reshape(4, 4).T
    t = np.eye(4)
    t[:3, 3] = node.get("translation", [0, 0, 0])
    x, y, z, w = node.get("rotation", [0, 0, 0, 1])
    r = np.eye(4)
    r[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    s = np.diag([*node.get("scale", [1, 1, 1]), 1.0])
    return t @ r @ s


def load_glb(path: str | Path) -> Mesh:
    """A .glb as one :class:`Mesh` (ours exactly; foreign files as described above)."""
    path = Path(path)
    try:
        gltf, blob = _read_glb(path)
    except FileNotFoundError:
        raise GltfError(f"{path}: no such file") from None
    if gltf.get("asset", {}).get("generator") == "emostudy.stimuli_gen":
        return _load_ours(gltf, blob)
    return _load_foreign(gltf, blob, path)


def _load_ours(gltf: dict, blob: bytes) -> Mesh:
    m = gltf["meshes"][0]
    prim = m["primitives"][0]
    a = prim["attributes"]
    extras = m.get("extras", {})
    mesh = Mesh(_accessor(gltf, blob, a["POSITION"]), _accessor(gltf, blob, a["COLOR_0"]),
                _accessor(gltf, blob, prim["indices"]).reshape(-1, 3).astype(np.uint32))
    for name, t in zip(extras.get("targetNames", []), prim.get("targets", []), strict=True):
        mesh.targets[name] = _accessor(gltf, blob, t["POSITION"])
    for jname, meta in extras.get("joints", {}).items():
        w = _accessor(gltf, blob, a[f"_W_{jname.upper()}"])[:, 0]
        mesh.joints[jname] = Joint(np.array(meta["origin"]), np.array(meta["axis"]), w)
    mesh.groups = {k: np.arange(s, s + n) for k, (s, n) in extras.get("groups", {}).items()}
    return mesh


def _load_foreign(gltf: dict, blob: bytes, path: Path) -> Mesh:
    if "buffers" in gltf and any("uri" in b for b in gltf["buffers"]):
        raise GltfError(f"{path}: external buffers are not supported; use a .glb")
    nodes = gltf.get("nodes", [])
    world: dict[int, np.ndarray] = {}

    def visit(i: int, parent: np.ndarray) -> None:
        world[i] = parent @ _node_matrix(nodes[i])
        for c in nodes[i].get("children", []):
            visit(c, world[i])

    scene = gltf.get("scenes", [{}])[gltf.get("scene", 0)]
    for root in scene.get("nodes", range(len(nodes))):
        visit(root, np.eye(4))
    materials = gltf.get("materials", [])
    pos, col, faces, target_parts = [], [], [], []
    names: list[str] = []
    start = 0
    for i, node in enumerate(nodes):
        if "mesh" not in node or i not in world:
            continue
        gm = gltf["meshes"][node["mesh"]]
        tnames = gm.get("extras", {}).get("targetNames", [])
        mat = world[i]
        for prim in gm["primitives"]:
            if prim.get("mode", 4) != 4:
                continue
            p = _accessor(gltf, blob, prim["attributes"]["POSITION"]).astype(np.float64)
            p = p @ mat[:3, :3].T + mat[:3, 3]
            n = len(p)
            idx = (_accessor(gltf, blob, prim["indices"]).reshape(-1, 3)
                   if "indices" in prim else np.arange(n).reshape(-1, 3))
            color = [0.8, 0.8, 0.8]
            if "material" in prim:
                color = materials[prim["material"]].get("pbrMetallicRoughness", {}).get(
                    "baseColorFactor", [0.8, 0.8, 0.8, 1])[:3]
            if "COLOR_0" in prim["attributes"]:
                c = _accessor(gltf, blob, prim["attributes"]["COLOR_0"])[:, :3]
                col.append(c.astype(np.float64) * np.asarray(color))
            else:
                col.append(np.tile(color, (n, 1)))
            pos.append(p)
            faces.append(idx.astype(np.int64) + start)
            part = {}
            for k, t in enumerate(prim.get("targets", [])):
                name = tnames[k] if k < len(tnames) else f"target_{k}"
                if "POSITION" in t:
                    part[name] = _accessor(gltf, blob, t["POSITION"]).astype(np.float64) \
                        @ mat[:3, :3].T
                    if name not in names:
                        names.append(name)
            target_parts.append((start, n, part))
            start += n
    if not pos:
        raise GltfError(f"{path}: no triangle meshes")
    mesh = Mesh(np.concatenate(pos).astype(np.float32), np.concatenate(col).astype(np.float32),
                np.concatenate(faces).astype(np.uint32))
    for name in names:
        t = np.zeros((start, 3))
        for s, n, part in target_parts:
            if name in part:
                t[s:s + n] = part[name]
        mesh.targets[name] = t.astype(np.float32)
    return mesh
