"""glTF 2.0 binary (.glb): the reader, of ours and of foreign characters.

Ours (written by :mod:`stimuli_gen.characters.gltf_write`) are standard glTF that Blender
and three.js animate: one mesh, one primitive with POSITION, NORMAL, COLOR_0 and uint32
indices; each morph target a sparse POSITION accessor, named in ``mesh.extras.targetNames``;
the joints a skin (``JOINTS_0``/``WEIGHTS_0``): a root bone (the head, which every vertex
follows) and a child bone per jaw, lid and eyeball, each at its pivot, so that turning a
bone turns what it carries. Our rotation joints blend exactly as linear blend skinning does
(``p + w·(R p − p)`` is the bone's ``w`` and the root's ``1 − w``); ``mesh.extras.joints``
keeps each joint's bone and axis (the two eye turns share the eyeball's bone), and
``mesh.extras.groups`` the vertex groups. Saving then loading gives the same arrays, bit
for bit.

Foreign files (e.g. three.js' RobotExpressive, a VRM avatar) are read by
:class:`GltfDocument` (checked: a truncated chunk or an accessor past its buffer is an
error, not garbage) and gathered into one mesh by :mod:`stimuli_gen.characters.scene`.
"""

from __future__ import annotations

import contextlib
import json
import struct
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from emostudy.errors import InputError
from emostudy.userfiles import check_regular_file
from stimuli_gen.characters.gltf_codecs import DECODED, DRACO, MESHOPT, draco_arrays, meshopt_view
from stimuli_gen.characters.mesh import Joint, Mesh

__all__ = ["load_glb", "GltfError", "GltfDocument"]

_COMPONENT = {
    5120: np.int8,
    5121: np.uint8,
    5122: np.int16,
    5123: np.uint16,
    5125: np.uint32,
    5126: np.float32,
}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


# What a character file may take before anything is allocated for it (issue 47: crafted
# files read /dev/zero, took 5 GB for a JSON chunk, or crashed the reader).
MAX_FILE_BYTES = 512 * 1024 * 1024  # the file, and each buffer or image file beside it
MAX_JSON_BYTES = 64 * 1024 * 1024
MAX_VALUES = 64 * 1024 * 1024  # numbers in one accessor (count × width)
_LISTS = ("buffers", "bufferViews", "accessors", "nodes", "meshes", "materials", "textures",
          "images", "skins", "scenes", "samplers")  # fmt: skip


class GltfError(InputError):
    """A glTF file this reader cannot use."""


def read_regular(path: Path, what: str, links: bool = True) -> bytes:
    """The bytes of a regular file of at most :data:`MAX_FILE_BYTES` (a device, a FIFO, a
    folder or, with ``links=False``, a symbolic link is refused before it is read)."""
    check_regular_file(path, what, MAX_FILE_BYTES, GltfError, links=links)
    try:
        return path.read_bytes()
    except OSError as exc:
        raise GltfError(f"{what}: cannot read: {exc.strerror}") from None


def _integer(value, where: str, low: int = 0, high: int | None = None) -> int:
    if (
        isinstance(value, bool)
        or not isinstance(value, int)
        or value < low
        or (high is not None and value > high)
    ):
        bounds = f"{low}..{high}" if high is not None else f"≥ {low}"
        raise GltfError(f"{where} must be a whole number {bounds}, not {value!r}")
    return value


def _node_matrix(node: dict) -> np.ndarray:
    if "matrix" in node:
        return np.array(node["matrix"], dtype=np.float64).reshape(4, 4).T
    t = np.eye(4)
    t[:3, 3] = node.get("translation", [0, 0, 0])
    x, y, z, w = node.get("rotation", [0, 0, 0, 1])
    r = np.eye(4)
    r[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    s = np.diag([*node.get("scale", [1, 1, 1]), 1.0])
    return t @ r @ s


class GltfDocument:
    """A glTF 2.0 file read and checked: its JSON, its buffers, accessors as arrays and the
    nodes' world matrices. ``.glb`` and ``.vrm`` are binary glTF; ``.gltf`` is JSON whose
    buffers are ``data:`` URIs or files beside it."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        data = read_regular(self.path, str(self.path))
        if data[:4] == b"glTF":
            self.json, blob = self._binary(data)
        elif data.lstrip()[:1] == b"{":
            self.json, blob = self._parse_json(data), None
        else:
            raise GltfError(f"{self.path}: not a glTF file (neither binary glTF nor glTF JSON)")
        self._check_layout()
        version = str(self.json["asset"].get("version", ""))
        if not version.startswith("2."):
            raise GltfError(f"{self.path}: glTF version {version or '(none)'}, need 2.0")
        unknown = sorted(set(self.json.get("extensionsRequired", [])) - DECODED)
        if unknown:
            raise GltfError(
                f"{self.path}: needs {', '.join(unknown)}, which this reader does not decode "
                f"(it decodes {', '.join(sorted(DECODED))}); export it again without them"
            )
        self._views: dict[int, bytes] = {}  # decoded meshopt views
        self._draco: dict[int, np.ndarray] = {}  # accessor → decoded Draco array
        with self.checked():
            self.buffers = [
                self._buffer(k, b, blob) for k, b in enumerate(self.json.get("buffers", []))
            ]
            self._draco_of = {  # accessor → (mesh, primitive) whose Draco data holds it
                acc: (m, p)
                for m, mesh in enumerate(self.json.get("meshes", []))
                for p, prim in enumerate(mesh.get("primitives", []))
                if DRACO in prim.get("extensions", {})
                for acc in [*prim.get("attributes", {}).values(), prim.get("indices")]
                if isinstance(acc, int)
            }

    def _check_layout(self) -> None:
        """The top level's types: what the reader indexes is what the spec says it is."""
        js = self.json
        if not isinstance(js.get("asset"), dict):
            raise GltfError(f"{self.path}: 'asset' must be an object, not {js.get('asset')!r}")
        for key in _LISTS:
            items = js.get(key, [])
            if not isinstance(items, list) or not all(isinstance(x, dict) for x in items):
                raise GltfError(f"{self.path}: '{key}' must be a list of objects")
        required = js.get("extensionsRequired", [])
        if not isinstance(required, list) or not all(isinstance(x, str) for x in required):
            raise GltfError(f"{self.path}: 'extensionsRequired' must be a list of names")

    def _binary(self, data: bytes) -> tuple[dict, bytes | None]:
        if len(data) < 20:
            raise GltfError(f"{self.path}: truncated: {len(data)} bytes, no glTF header")
        _, version, total = struct.unpack_from("<III", data, 0)
        if version != 2:
            raise GltfError(f"{self.path}: binary glTF version {version}, need 2")
        if total > len(data):
            raise GltfError(
                f"{self.path}: truncated: the header declares {total} bytes, "
                f"the file has {len(data)}"
            )
        off, gltf, blob = 12, None, None
        while off + 8 <= total:
            length, kind = struct.unpack_from("<II", data, off)
            if off + 8 + length > total:
                name = {0x4E4F534A: "JSON", 0x004E4942: "BIN"}.get(kind, hex(kind))
                raise GltfError(
                    f"{self.path}: truncated {name} chunk: it declares {length} "
                    f"bytes, {total - off - 8} remain"
                )
            chunk = data[off + 8 : off + 8 + length]
            if kind == 0x4E4F534A:
                gltf = self._parse_json(chunk)
            elif kind == 0x004E4942 and blob is None:
                blob = chunk
            off += 8 + length
        if gltf is None:
            raise GltfError(f"{self.path}: no JSON chunk")
        return gltf, blob

    def _parse_json(self, text: bytes) -> dict:
        if len(text) > MAX_JSON_BYTES:
            raise GltfError(
                f"{self.path}: its JSON has {len(text) / 2**20:.0f} MB, more than the "
                f"{MAX_JSON_BYTES // 2**20} MB a character's may have"
            )
        try:
            gltf = json.loads(text)
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise GltfError(f"{self.path}: the glTF JSON does not parse: {exc}") from None
        if not isinstance(gltf, dict):
            raise GltfError(f"{self.path}: the glTF JSON is not an object")
        return gltf

    def _buffer(self, k: int, spec: dict, blob: bytes | None) -> bytes | None:
        uri = spec.get("uri")
        if uri is None and any(
            (spec.get("extensions", {}).get(e) or {}).get("fallback") for e in MESHOPT
        ):
            return None  # a meshopt fallback: only compressed views read it
        data = (blob or b"") if uri is None else self.resource(uri, f"buffers[{k}]")
        need = _integer(spec.get("byteLength", 0), f"{self.path}: buffers[{k}].byteLength")
        if len(data) < need:
            raise GltfError(
                f"{self.path}: truncated: buffers[{k}] declares {need} bytes, "
                f"the file has {len(data)}"
            )
        return data

    def resource(self, uri: str, where: str) -> bytes:
        """The bytes of a ``data:`` URI, or of a file beside a .gltf (never outside its
        folder)."""
        if uri.startswith("data:"):
            import base64
            import binascii

            try:
                return base64.b64decode(uri.split(",", 1)[1], validate=True)
            except (IndexError, binascii.Error):
                raise GltfError(f"{self.path}: {where}: a data URI that is not base64") from None
        from urllib.parse import unquote

        name = Path(unquote(uri))
        if (
            name.is_absolute()
            or ".." in name.parts
            or ":" in uri.split("/")[0]
            or "\x00" in str(name)
        ):
            raise GltfError(f"{self.path}: {where}: uri {uri!r} must be a file beside the .gltf")
        return read_regular(self.path.parent / name, f"{self.path}: {where}: {uri!r}", links=False)

    @contextlib.contextmanager
    def checked(self) -> Iterator[None]:
        """Reading that meets a missing key or an index out of range in the JSON (a file
        another tool wrote badly) says so, naming the file, instead of failing inside."""
        try:
            yield
        except GltfError:
            raise
        except (KeyError, IndexError, TypeError, AttributeError, ValueError) as exc:
            raise GltfError(f"{self.path}: malformed glTF ({type(exc).__name__}: {exc})") from None

    def view_bytes(self, index: int, where: str) -> bytes:
        """The bytes of buffer view ``index`` (an embedded image, say)."""
        length = self.json["bufferViews"][index]["byteLength"]
        buf, start = self._view(index, 0, length, where)
        return buf[start : start + length]

    def _view(self, index: int, offset: int, nbytes: int, where: str) -> tuple[bytes, int]:
        try:
            view = self.json["bufferViews"][index]
            buf = self.buffers[view["buffer"]]
        except (KeyError, IndexError, TypeError):
            raise GltfError(f"{self.path}: {where}: bufferView {index} does not exist") from None
        vw = f"{self.path}: bufferViews[{index}]"
        _integer(offset, f"{self.path}: {where}.byteOffset")
        base = _integer(view.get("byteOffset", 0), vw + ".byteOffset")
        _integer(view["byteLength"], vw + ".byteLength")
        compressed = [e for e in MESHOPT if e in view.get("extensions", {})]
        if compressed:
            if index not in self._views:
                self._views[index] = meshopt_view(self, index, view["extensions"][compressed[0]])
            buf, base = self._views[index], 0
        elif buf is None:
            raise GltfError(
                f"{self.path}: {where}: bufferView {index} reads a meshopt fallback buffer, "
                "which holds no data"
            )
        start = base + offset
        if start + nbytes > base + view["byteLength"] or start + nbytes > len(buf):
            raise GltfError(
                f"{self.path}: {where} reads past the end of its buffer (truncated file?)"
            )
        return buf, start

    def accessor(self, index: int) -> np.ndarray:
        """Accessor ``index`` as a (count, width) array (normalised integers as floats)."""
        where = f"accessors[{index}]"
        try:
            acc = self.json["accessors"][index]
            dtype = np.dtype(_COMPONENT[acc["componentType"]])
            width = _WIDTH[acc["type"]]
            count = _integer(acc["count"], f"{self.path}: {where}.count", 0, MAX_VALUES // width)
            offset = _integer(acc.get("byteOffset", 0), f"{self.path}: {where}.byteOffset")
        except (KeyError, IndexError, TypeError):
            raise GltfError(f"{self.path}: {where} is missing or malformed") from None
        if index in self._draco_of:
            out = self._draco_accessor(index, count, width, dtype)
        elif "bufferView" in acc:
            view = acc["bufferView"]
            if not isinstance(view, int) or not 0 <= view < len(self.json.get("bufferViews", [])):
                raise GltfError(f"{self.path}: {where}: bufferView {view!r} does not exist")
            element = dtype.itemsize * width
            stride = _integer(
                self.json["bufferViews"][view].get("byteStride", element),
                f"{self.path}: bufferViews[{view}].byteStride",
                element,
                max(element, 252),
            )
            nbytes = stride * max(count - 1, 0) + dtype.itemsize * width if count else 0
            buf, start = self._view(view, offset, nbytes, where)
            raw = np.frombuffer(buf, dtype=np.uint8, count=nbytes, offset=start)
            rows = np.lib.stride_tricks.as_strided(
                raw, (count, dtype.itemsize * width), (stride, 1)
            )
            out = np.ascontiguousarray(rows).view(dtype).reshape(count, width).copy()
        else:
            out = np.zeros((count, width), dtype=dtype)
        if "sparse" in acc:
            sp = acc["sparse"]
            n = _integer(sp["count"], f"{self.path}: {where}.sparse.count", 1, count)
            itype = np.dtype(_COMPONENT[sp["indices"]["componentType"]])
            buf, start = self._view(
                sp["indices"]["bufferView"],
                sp["indices"].get("byteOffset", 0),
                n * itype.itemsize,
                where + ".sparse.indices",
            )
            idx = np.frombuffer(buf, dtype=itype, count=n, offset=start).astype(np.int64)
            buf, start = self._view(
                sp["values"]["bufferView"],
                sp["values"].get("byteOffset", 0),
                n * width * dtype.itemsize,
                where + ".sparse.values",
            )
            if n and (idx.min() < 0 or idx.max() >= count):
                raise GltfError(f"{self.path}: {where}: sparse indices out of range")
            out[idx] = np.frombuffer(buf, dtype=dtype, count=n * width, offset=start).reshape(
                -1, width
            )
        if acc.get("normalized") and dtype.kind in "ui":
            # Signed: c / max, at least -1 (the spec's rule).
            out = np.maximum(out.astype(np.float32) / np.iinfo(dtype.name).max, -1.0)
        return out

    def _draco_accessor(self, index: int, count: int, width: int, dtype) -> np.ndarray:
        if index not in self._draco:
            m, p = self._draco_of[index]
            prim = self.json["meshes"][m]["primitives"][p]
            self._draco.update(draco_arrays(self, prim, f"meshes[{m}] primitive {p}"))
        values = self._draco.get(index)
        if values is None or values.shape != (count, width):
            got = "nothing" if values is None else f"{values.shape[0]} × {values.shape[1]}"
            raise GltfError(
                f"{self.path}: accessors[{index}] declares {count} × {width} values, its Draco "
                f"data decodes to {got}"
            )
        return values.astype(dtype, copy=True)

    def world_matrices(self) -> dict[int, np.ndarray]:
        """Each node of the default scene → its 4 × 4 world matrix (rest transforms)."""
        nodes = self.json.get("nodes", [])
        world: dict[int, np.ndarray] = {}

        def visit(i: int, parent: np.ndarray, depth: int) -> None:
            if i in world or depth > 256:
                raise GltfError(f"{self.path}: the node hierarchy has a cycle at node {i}")
            world[i] = parent @ _node_matrix(nodes[i])
            if not np.isfinite(world[i]).all():
                raise GltfError(f"{self.path}: nodes[{i}]: its transform is not finite")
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
    mesh = Mesh(
        doc.accessor(a["POSITION"]),
        doc.accessor(a["COLOR_0"]),
        doc.accessor(prim["indices"]).reshape(-1, 3).astype(np.uint32),
    )
    for name, t in zip(extras.get("targetNames", []), prim.get("targets", []), strict=True):
        mesh.targets[name] = doc.accessor(t["POSITION"])
    if extras.get("joints"):
        if "skins" not in doc.json:
            raise GltfError(
                f"{doc.path}: written by an older emostudy (joints as _W_ "
                "attributes); build it again (`emostudy characters build`, or "
                "`characters import` for your own)"
            )
        skin = doc.json["skins"][doc.json["nodes"][0]["skin"]]
        bone_index = {doc.json["nodes"][j]["name"]: k for k, j in enumerate(skin["joints"])}
        jj, ww = doc.accessor(a["JOINTS_0"]), doc.accessor(a["WEIGHTS_0"])
        for jname, meta in extras["joints"].items():
            if meta["all"]:
                w = np.ones(mesh.n_vertices, dtype=np.float32)
            else:
                w = np.where(jj == bone_index[meta["bone"]], ww, 0).sum(1, dtype=np.float32)
            mesh.joints[jname] = Joint(np.array(meta["origin"]), np.array(meta["axis"]), w)
    mesh.groups = {k: np.arange(s, s + n) for k, (s, n) in extras.get("groups", {}).items()}
    return mesh


def _load_foreign(doc: GltfDocument) -> Mesh:
    from stimuli_gen.characters.scene import read_scene

    return read_scene(doc).mesh()
