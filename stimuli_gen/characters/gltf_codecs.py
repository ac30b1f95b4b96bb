"""The compression and texture extensions the web's glTF tools write, decoded by registry
packages (PyPI ``meshoptimizer``, ``DracoPy``, Pillow): this module only finds the bytes,
hands them over and checks what comes back.

- ``EXT_meshopt_compression`` / ``KHR_meshopt_compression`` (gltfpack, glTF-Transform's
  ``meshopt``): a buffer view's bytes are the decoded stream (attributes, triangles or
  indices, then the octahedral, quaternion or exponential filter); the fallback buffer it
  points at may hold nothing.
- ``KHR_draco_mesh_compression`` (glTF-Transform's ``draco``, Blender): a primitive's
  indices and attributes are decoded together; its accessors take the decoded arrays.
- ``KHR_mesh_quantization``: integer positions, normals and UVs are plain accessors (the
  node's transform dequantises them); nothing to decode.
- ``KHR_texture_transform``: the UVs a texture is sampled at, offset, rotated and scaled.
- ``EXT_texture_webp`` (Pillow decodes WebP) and ``KHR_texture_basisu`` (KTX2): a
  texture's image is its extension's source; KTX2 is used through its PNG/JPEG fallback,
  and without one it is an error naming what would decode it (we found no KTX2 file or
  encoder in a registry to test a decoder on).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from stimuli_gen.characters.gltf import GltfDocument

__all__ = [
    "MESHOPT",
    "DRACO",
    "DECODED",
    "meshopt_view",
    "draco_arrays",
    "texture_image",
    "transformed_uv",
]

MESHOPT = ("EXT_meshopt_compression", "KHR_meshopt_compression")
DRACO = "KHR_draco_mesh_compression"
# Required extensions this reader decodes (here) or reads as they are (the rest only
# change the look, or are plain accessors).
DECODED = {
    *MESHOPT,
    DRACO,
    "KHR_mesh_quantization",
    "KHR_texture_transform",
    "EXT_texture_webp",
    "KHR_texture_basisu",
    "KHR_materials_unlit",
    "KHR_materials_emissive_strength",
}
MAX_DECODED_BYTES = 256 * 1024 * 1024  # one decoded buffer view


def _error(doc: GltfDocument, text: str) -> Exception:
    from stimuli_gen.characters.gltf import GltfError

    return GltfError(f"{doc.path}: {text}")


def meshopt_view(doc: GltfDocument, index: int, ext: dict) -> bytes:
    """The decoded bytes of buffer view ``index`` (its meshopt extension ``ext``)."""
    import meshoptimizer

    from stimuli_gen.characters.gltf import _integer

    where = f"bufferViews[{index}].extensions (meshopt)"
    count = _integer(ext.get("count"), f"{doc.path}: {where}.count", 0)
    stride = _integer(ext.get("byteStride"), f"{doc.path}: {where}.byteStride", 1, 256)
    length = _integer(ext.get("byteLength"), f"{doc.path}: {where}.byteLength", 0)
    offset = _integer(ext.get("byteOffset", 0), f"{doc.path}: {where}.byteOffset", 0)
    if count * stride > MAX_DECODED_BYTES:
        raise _error(doc, f"{where}: {count} × {stride} bytes decoded, more than a view may")
    try:
        source = doc.buffers[ext["buffer"]]
    except (KeyError, IndexError, TypeError):
        raise _error(doc, f"{where}: buffer {ext.get('buffer')!r} does not exist") from None
    if source is None or offset + length > len(source):
        raise _error(doc, f"{where}: its compressed bytes lie past the end of their buffer")
    data = source[offset : offset + length]
    mode, filt = ext.get("mode", "ATTRIBUTES"), ext.get("filter", "NONE")
    try:
        if mode == "ATTRIBUTES":
            if stride % 4:
                raise ValueError(f"byteStride {stride} is not a multiple of 4")
            out = meshoptimizer.decode_vertex_buffer(count, stride, data, np.dtype(f"V{stride}"))
            raw = np.frombuffer(out.tobytes(), np.uint8).copy()
            decode = {
                "NONE": None,
                "OCTAHEDRAL": meshoptimizer.decode_filter_oct,
                "QUATERNION": meshoptimizer.decode_filter_quat,
                "EXPONENTIAL": meshoptimizer.decode_filter_exp,
            }
            if filt not in decode:
                raise ValueError(f"unknown filter {filt!r}")
            if decode[filt] is not None:
                raw = decode[filt](raw, count, stride)
            return raw.tobytes()
        if mode in ("TRIANGLES", "INDICES"):
            if stride not in (2, 4):
                raise ValueError(f"indices of {stride} bytes (2 or 4)")
            fn = (
                meshoptimizer.decode_index_buffer
                if mode == "TRIANGLES"
                else meshoptimizer.decode_index_sequence
            )
            # The decoder writes count × stride bytes at the start of its uint32 array.
            return fn(count, stride, data).tobytes()[: count * stride]
        raise ValueError(f"unknown mode {mode!r}")
    except (ValueError, RuntimeError) as exc:
        raise _error(doc, f"{where}: cannot decode: {exc}") from None


def draco_arrays(doc: GltfDocument, prim: dict, where: str) -> dict[int, np.ndarray]:
    """Accessor index → decoded array (count × width) for a Draco-compressed primitive:
    its indices and every attribute the extension lists."""
    import DracoPy

    ext = prim["extensions"][DRACO]
    data = doc.view_bytes(ext["bufferView"], f"{where} (Draco)")
    try:
        mesh = DracoPy.decode(data)
    except Exception as exc:  # DracoPy raises its own FileTypeException and others
        raise _error(doc, f"{where}: the Draco data does not decode: {exc}") from None
    out: dict[int, np.ndarray] = {}
    if "indices" in prim:
        faces = getattr(mesh, "faces", None)
        if faces is None:
            raise _error(doc, f"{where}: the Draco data is a point cloud, not triangles")
        out[prim["indices"]] = np.asarray(faces, dtype=np.uint32).reshape(-1, 1)
    for name, uid in ext.get("attributes", {}).items():
        if name not in prim.get("attributes", {}):
            continue
        attr = mesh.get_attribute_by_unique_id(uid)
        if attr is None:
            raise _error(doc, f"{where}: Draco has no attribute {uid} for {name}")
        values = np.asarray(attr["data"])
        out[prim["attributes"][name]] = values.reshape(len(values), -1)
    return out


def texture_image(doc: GltfDocument, texture: int) -> int:
    """The image index texture ``texture`` shows: WebP's, a KTX2 texture's fallback, or
    its own source."""
    spec = doc.json["textures"][texture]
    ext = spec.get("extensions", {})
    if "EXT_texture_webp" in ext:
        return ext["EXT_texture_webp"]["source"]
    if "source" in spec:
        return spec["source"]
    if "KHR_texture_basisu" in ext:
        raise _error(
            doc,
            f"textures[{texture}] is KTX2 (Basis Universal) with no PNG or JPEG fallback, "
            "which this reader does not decode (PyPI's opengl-basisu or KTX-Software's "
            "`ktx extract` would); export the textures again as PNG or WebP",
        )
    unknown = ", ".join(sorted(ext)) or "none"
    raise _error(doc, f"textures[{texture}] has no image source (extensions: {unknown})")


def transformed_uv(uv: np.ndarray, info: dict) -> np.ndarray:
    """UVs through a texture info's ``KHR_texture_transform`` (offset, rotation, scale):
    uv' = T · R · S · uv, as the extension defines."""
    tt = info.get("extensions", {}).get("KHR_texture_transform")
    if not tt:
        return uv
    sx, sy = tt.get("scale", [1.0, 1.0])
    ox, oy = tt.get("offset", [0.0, 0.0])
    r = float(tt.get("rotation", 0.0))
    c, s = np.cos(r), np.sin(r)
    u, v = uv[:, 0] * sx, uv[:, 1] * sy
    return np.c_[c * u + s * v + ox, -s * u + c * v + oy]
