"""glTF 2.0 binary (.glb) for our meshes, and a reader for foreign characters.

Ours: one mesh, one primitive with POSITION, NORMAL, COLOR_0 and uint32 indices; each morph
target a sparse POSITION accessor, named in ``mesh.extras.targetNames``; each joint's
per-vertex weights an application-specific attribute ``_W_<JOINT>`` with its pivot and axis
in ``mesh.extras.joints``; vertex groups in ``mesh.extras.groups``. Saving then loading gives
the same arrays, bit for bit.

Foreign files (e.g. three.js' RobotExpressive, a VRM avatar) are read by
:class:`GltfDocument` (checked: a truncated chunk or an accessor past its buffer is an
error, not garbage) and gathered into one mesh by :mod:`stimuli_gen.characters.scene`.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np

from emostudy.atomic import atomic_write_bytes
from emostudy.errors import InputError
from stimuli_gen.characters.mesh import Joint, Mesh, vertex_normals

__all__ = ["save_glb", "load_glb", "GltfError", "GltfDocument"]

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


class GltfDocument:
    """A glTF 2.0 file read and checked: its JSON, its buffers, accessors as arrays and the
    nodes' world matrices. ``.glb`` and ``.vrm`` are binary glTF; ``.gltf`` is JSON whose
    buffers are ``data:`` URIs or files beside it."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        try:
            data = self.path.read_bytes()
        except FileNotFoundError:
            raise GltfError(f"{self.path}: no such file") from None
        except OSError as exc:
            raise GltfError(f"{self.path}: cannot read: {exc.strerror}") from None
        if data[:4] == b"glTF":
            self.json, blob = self._binary(data)
        elif data.lstrip()[:1] == b"{":
            self.json, blob = self._parse_json(data), None
        else:
            raise GltfError(f"{self.path}: not a glTF file (neither binary glTF nor glTF JSON)")
        version = str(self.json.get("asset", {}).get("version", ""))
        if not version.startswith("2."):
            raise GltfError(f"{self.path}: glTF version {version or '(none)'}, need 2.0")
        self.buffers = [self._buffer(k, b, blob) for k, b in
                        enumerate(self.json.get("buffers", []))]

    def _binary(self, data: bytes) -> tuple[dict, bytes | None]:
        if len(data) < 20:
            raise GltfError(f"{self.path}: truncated: {len(data)} bytes, no glTF header")
        _, version, total = struct.unpack_from("<III", data, 0)
        if version != 2:
            raise GltfError(f"{self.path}: binary glTF version {version}, need 2")
        if total > len(data):
            raise GltfError(f"{self.path}: truncated: the header declares {total} bytes, "
                            f"the file has {len(data)}")
        off, gltf, blob = 12, None, None
        while off + 8 <= total:
            length, kind = struct.unpack_from("<II", data, off)
            if off + 8 + length > total:
                name = {0x4E4F534A: "JSON", 0x004E4942: "BIN"}.get(kind, hex(kind))
                raise GltfError(f"{self.path}: truncated {name} chunk: it declares {length} "
                                f"bytes, {total - off - 8} remain")
            chunk = data[off + 8: off + 8 + length]
            if kind == 0x4E4F534A:
                gltf = self._parse_json(chunk)
            elif kind == 0x004E4942 and blob is None:
                blob = chunk
            off += 8 + length
        if gltf is None:
            raise GltfError(f"{self.path}: no JSON chunk")
        return gltf, blob

    def _parse_json(self, text: bytes) -> dict:
        try:
            gltf = json.loads(text)
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise GltfError(f"{self.path}: the glTF JSON does not parse: {exc}") from None
        if not isinstance(gltf, dict):
            raise GltfError(f"{self.path}: the glTF JSON is not an object")
        return gltf

    def _buffer(self, k: int, spec: dict, blob: bytes | None) -> bytes:
        uri = spec.get("uri")
        if uri is None:
            data = blob or b""
        elif uri.startswith("data:"):
            import base64
            import binascii

            try:
                data = base64.b64decode(uri.split(",", 1)[1], validate=True)
            except (IndexError, binascii.Error):
                raise GltfError(f"{self.path}: buffers[{k}]: a data URI that is not "
                                "base64") from None
        else:
            from urllib.parse import unquote

            name = Path(unquote(uri))
            if name.is_absolute() or ".." in name.parts or ":" in uri.split("/")[0]:
                raise GltfError(f"{self.path}: buffers[{k}]: uri {uri!r} must be a file "
                                "beside the .gltf")
            try:
                data = (self.path.parent / name).read_bytes()
            except OSError:
                raise GltfError(f"{self.path}: buffers[{k}]: cannot read {uri!r} beside "
                                "it") from None
        need = int(spec.get("byteLength", 0))
        if len(data) < need:
            raise GltfError(f"{self.path}: truncated: buffers[{k}] declares {need} bytes, "
                            f"the file has {len(data)}")
        return data

    def _view(self, index: int, offset: int, nbytes: int, where: str) -> tuple[bytes, int]:
        try:
            view = self.json["bufferViews"][index]
            buf = self.buffers[view["buffer"]]
        except (KeyError, IndexError, TypeError):
            raise GltfError(f"{self.path}: {where}: bufferView {index} does not exist") from None
        start = view.get("byteOffset", 0) + offset
        if start + nbytes > view.get("byteOffset", 0) + view["byteLength"] or \
                start + nbytes > len(buf):
            raise GltfError(f"{self.path}: {where} reads past the end of its buffer "
                            "(truncated file?)")
        return buf, start

    def accessor(self, index: int) -> np.ndarray:
        """Accessor ``index`` as a (count, width) array (normalised integers as floats)."""
        where = f"accessors[{index}]"
        try:
            acc = self.json["accessors"][index]
            dtype = np.dtype(_COMPONENT[acc["componentType"]])
            width = _WIDTH[acc["type"]]
            count = int(acc["count"])
        except (KeyError, IndexError, TypeError):
            raise GltfError(f"{self.path}: {where} is missing or malformed") from None
        if "bufferView" in acc:
            stride = self.json["bufferViews"][acc["bufferView"]].get(
                "byteStride", dtype.itemsize * width)
            nbytes = stride * max(count - 1, 0) + dtype.itemsize * width if count else 0
            buf, start = self._view(acc["bufferView"], acc.get("byteOffset", 0), nbytes, where)
            raw = np.frombuffer(buf, dtype=np.uint8, count=nbytes, offset=start)
            rows = np.lib.stride_tricks.as_strided(raw, (count, dtype.itemsize * width),
                                                   (stride, 1))
            out = np.ascontiguousarray(rows).view(dtype).reshape(count, width).copy()
        else:
            out = np.zeros((count, width), dtype=dtype)
        if "sparse" in acc:
            sp = acc["sparse"]
            n = int(sp["count"])
            itype = np.dtype(_COMPONENT[sp["indices"]["componentType"]])
            buf, start = self._view(sp["indices"]["bufferView"],
                                    sp["indices"].get("byteOffset", 0), n * itype.itemsize,
                                    where + ".sparse.indices")
            idx = np.frombuffer(buf, dtype=itype, count=n, offset=start).astype(np.int64)
            buf, start = self._view(sp["values"]["bufferView"],
                                    sp["values"].get("byteOffset", 0),
                                    n * width * dtype.itemsize, where + ".sparse.values")
            if n and (idx.min() < 0 or idx.max() >= count):
                raise GltfError(f"{self.path}: {where}: sparse indices out of range")
            out[idx] = np.frombuffer(buf, dtype=dtype, count=n * width,
                                     offset=start).reshape(-1, width)
        if acc.get("normalized") and dtype.kind in "ui":
            out = out.astype(np.float32) / np.iinfo(dtype).max
        return out

    def world_matrices(self) -> dict[int, np.ndarray]:
        """Each node of the default scene → its 4 × 4 world matrix (rest transforms)."""
        nodes = self.json.get("nodes", [])
        world: dict[int, np.ndarray] = {}

        def visit(i: int, parent: np.ndarray, depth: int) -> None:
            if i in world or depth > 256:
                raise GltfError(f"{self.path}: the node hierarchy has a cycle at node {i}")
            world[i] = parent @ _node_matrix(nodes[i])
            for c in nodes[i].get("children", []):
                visit(c, world[i], depth + 1)

        scenes = self.json.get("scenes") or [{"nodes": list(range(len(nodes)))}]
        scene = scenes[self.json.get("scene", 0)]
        children = {c for n in nodes for c in n.get("children", [])}
        for root in scene.get("nodes", [i for i in range(len(nodes)) if i not in children]):
            visit(root, np.eye(4), 0)
        return world


def load_glb(path: str | Path) -> Mesh:
    """A glTF file as one :class:`Mesh` (ours exactly; foreign files as described above)."""
    doc = GltfDocument(path)
    if doc.json.get("asset", {}).get("generator") == "emostudy.stimuli_gen":
        return _load_ours(doc)
    return _load_foreign(doc)


def _load_ours(doc: GltfDocument) -> Mesh:
    m = doc.json["meshes"][0]
    prim = m["primitives"][0]
    a = prim["attributes"]
    extras = m.get("extras", {})
    mesh = Mesh(doc.accessor(a["POSITION"]), doc.accessor(a["COLOR_0"]),
                doc.accessor(prim["indices"]).reshape(-1, 3).astype(np.uint32))
    for name, t in zip(extras.get("targetNames", []), prim.get("targets", []), strict=True):
        mesh.targets[name] = doc.accessor(t["POSITION"])
    for jname, meta in extras.get("joints", {}).items():
        w = doc.accessor(a[f"_W_{jname.upper()}"])[:, 0]
        mesh.joints[jname] = Joint(np.array(meta["origin"]), np.array(meta["axis"]), w)
    mesh.groups = {k: np.arange(s, s + n) for k, (s, n) in extras.get("groups", {}).items()}
    return mesh


def _load_foreign(doc: GltfDocument) -> Mesh:
    from stimuli_gen.characters.scene import read_scene

    return read_scene(doc).mesh()
