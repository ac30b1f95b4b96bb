"""A foreign glTF scene gathered into one mesh, at its rest pose, with what a rig needs.

Every triangle primitive of every mesh node of the default scene, in world space: a rigid
node by its world matrix, a skinned one by its joints' world matrices times their inverse
bind matrices (the bind pose, as a viewer shows the file before any animation). Each
primitive's material is kept as a :class:`~stimuli_gen.characters.bake.Look` (base colour
× vertex colour, the base-colour texture and its UVs, the alpha mode, the emissive
colour), which :func:`~stimuli_gen.characters.bake.bake` turns into the vertex colours we
draw; :attr:`Scene.colors` is the texture sampled at the file's own vertices.

Morph targets are named from ``mesh.extras.targetNames`` (three.js, Blender) or the
primitive's ``extras.targetNames``; targets of the same name on several meshes are one
shape. :meth:`Scene.bone_weights` tells how much each vertex follows a node (its skin
weights over the node's subtree, or 1 for meshes parented under it), which is how a jaw or
eye bone becomes a joint of our rig.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from stimuli_gen.characters.bake import Look, bake, sample
from stimuli_gen.characters.gltf import GltfDocument, GltfError
from stimuli_gen.characters.gltf_codecs import texture_image, transformed_uv
from stimuli_gen.characters.mesh import Mesh

__all__ = ["Scene", "read_scene"]


@dataclass
class Scene:
    doc: GltfDocument
    positions: np.ndarray  # V × 3, world
    colors: np.ndarray  # V × 3 in [0, 1]
    faces: np.ndarray  # F × 3
    targets: dict[str, np.ndarray]  # name → V × 3 offsets, world
    owner: np.ndarray  # V: the mesh node each vertex comes from
    skin: dict[int, np.ndarray]  # joint node → V skin weights
    world: dict[int, np.ndarray]  # node → 4 × 4 world matrix
    # (mesh index, target index) and (node index, target index) → target name
    slots: dict[tuple[str, int, int], str] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)  # primitives left out, and why
    looks: list[Look] = field(default_factory=list)  # each primitive's material

    def raw_mesh(self) -> Mesh:
        """The gathered mesh as it is: every triangle, the texture at the vertices."""
        m = Mesh(
            self.positions.astype(np.float32),
            self.colors.astype(np.float32),
            self.faces.astype(np.uint32),
        )
        m.targets = {k: v.astype(np.float32) for k, v in self.targets.items()}
        return m

    def mesh(self) -> Mesh:
        """The mesh to draw at a glance: textures at the vertices, the triangles a cut-out or
        blended material leaves transparent there dropped (no split: see :func:`bake`)."""
        return bake(self.raw_mesh(), self.looks, None)[0]

    def subtree(self, node: int) -> set[int]:
        nodes = self.doc.json.get("nodes", [])
        out, todo = set(), [node]
        while todo:
            n = todo.pop()
            if n not in out:
                out.add(n)
                todo += nodes[n].get("children", [])
        return out

    def bone_weights(self, node: int) -> np.ndarray:
        """How much each vertex follows ``node`` (0–1): skin weights summed over its
        subtree, and 1 for vertices of mesh nodes inside the subtree."""
        sub = self.subtree(node)
        w = np.isin(self.owner, list(sub)).astype(np.float64)
        for j, sw in self.skin.items():
            if j in sub:
                w += sw
        return np.clip(w, 0.0, 1.0)

    def position(self, node: int) -> np.ndarray:
        return self.world[node][:3, 3].copy()


def _names(gm: dict, prim: dict) -> list[str]:
    return list(
        gm.get("extras", {}).get("targetNames") or prim.get("extras", {}).get("targetNames") or []
    )


def _texture_uv(
    doc: GltfDocument, material: dict, prim: dict, images: dict
) -> tuple[np.ndarray, np.ndarray] | None:
    """The base-colour texture (RGBA uint8) and the UVs it is sampled at (through
    ``KHR_texture_transform``), or None."""
    info = material.get("pbrMetallicRoughness", {}).get("baseColorTexture")
    if info is None:
        return None
    transform = info.get("extensions", {}).get("KHR_texture_transform", {})
    uv_name = f"TEXCOORD_{transform.get('texCoord', info.get('texCoord', 0))}"
    if uv_name not in prim["attributes"]:
        return None
    image = _image(doc, info["index"], images)
    uv = transformed_uv(doc.accessor(prim["attributes"][uv_name]).astype(np.float64), info)
    if not np.isfinite(uv).all():
        raise GltfError(f"{doc.path}: {uv_name} (or its texture transform) is not finite")
    return image, uv


MAX_TEXELS = 8192 * 8192  # a texture's pixels (VRM avatars ship 2048² to 4096²)


def _image(doc: GltfDocument, texture: int, cache: dict) -> np.ndarray:
    """Texture ``texture`` decoded (RGBA), once per scene (``cache``)."""
    import io

    from PIL import Image, UnidentifiedImageError

    if texture in cache:
        return cache[texture]
    try:
        source = texture_image(doc, texture)
        spec = doc.json["images"][source]
    except (KeyError, IndexError, TypeError):
        raise GltfError(f"{doc.path}: textures[{texture}] names no image") from None
    if "bufferView" in spec:
        data = doc.view_bytes(spec["bufferView"], f"images[{source}]")
    elif "uri" in spec:
        data = doc.resource(spec["uri"], f"images[{source}]")
    else:
        raise GltfError(f"{doc.path}: images[{source}] has neither a bufferView nor a uri")
    unreadable = (UnidentifiedImageError, OSError)
    too_large = (
        f"{doc.path}: images[{source}] declares more pixels than a character's texture may "
        f"have ({MAX_TEXELS // 2**20} M)"
    )
    try:
        opened = Image.open(io.BytesIO(data))  # reads the header only
    except Image.DecompressionBombError:
        raise GltfError(too_large) from None
    except unreadable:
        raise GltfError(f"{doc.path}: images[{source}] is not an image PIL can read") from None
    w, h = opened.size
    if w * h > MAX_TEXELS:
        raise GltfError(f"{too_large}: {w} x {h}")
    try:
        img = np.asarray(opened.convert("RGBA"))
    except unreadable:
        raise GltfError(f"{doc.path}: images[{source}] is not an image PIL can read") from None
    cache[texture] = img
    return img


def read_scene(doc: GltfDocument) -> Scene:
    """Gather ``doc``'s default scene (see the module docstring)."""
    with doc.checked():
        return _gather(doc)


def _gather(doc: GltfDocument) -> Scene:
    js = doc.json
    images: dict = {}
    nodes, meshes = js.get("nodes", []), js.get("meshes", [])
    materials = js.get("materials", [])
    world = doc.world_matrices()
    pos, owner, parts = [], [], []
    faces: list[np.ndarray] = []
    looks: list[tuple] = []
    slots: dict[tuple[str, int, int], str] = {}
    skin_parts: list[tuple[int, int, dict[int, np.ndarray]]] = []
    skipped: list[str] = []
    start = 0
    for i, node in enumerate(nodes):
        if "mesh" not in node or i not in world:
            continue
        try:
            gm = meshes[node["mesh"]]
        except (IndexError, TypeError):
            raise GltfError(
                f"{doc.path}: nodes[{i}] names mesh {node['mesh']}, which does not exist"
            ) from None
        skin = js["skins"][node["skin"]] if "skin" in node else None
        for pk, prim in enumerate(gm.get("primitives", [])):
            where = f"meshes[{node['mesh']}] ({gm.get('name', '')}) primitive {pk}"
            if prim.get("mode", 4) != 4:
                skipped.append(f"{where}: not triangles")
                continue
            mat = materials[prim["material"]] if "material" in prim else {}
            alpha_mode = mat.get("alphaMode", "OPAQUE")
            a = prim.get("attributes", {})
            if "POSITION" not in a:
                raise GltfError(f"{doc.path}: {where} has no POSITION")
            p = doc.accessor(a["POSITION"]).astype(np.float64)
            n = len(p)
            if skin is not None:
                linear, weights = _skin_matrices(doc, skin, prim, world, n)
            else:
                linear, weights = np.broadcast_to(world[i], (n, 4, 4)), {}
            p = np.einsum("vij,vj->vi", linear[:, :3, :3], p) + linear[:, :3, 3]
            if not np.isfinite(p).all():
                raise GltfError(f"{doc.path}: {where}: positions that are not finite")
            idx = doc.accessor(prim["indices"]).reshape(-1) if "indices" in prim else np.arange(n)
            if len(idx) % 3 or (len(idx) and (idx.max() >= n)):
                raise GltfError(
                    f"{doc.path}: {where}: indices do not make triangles of its {n} vertices"
                )
            base = np.asarray(
                mat.get("pbrMetallicRoughness", {}).get("baseColorFactor", [1.0, 1.0, 1.0, 1.0]),
                dtype=np.float64,
            )
            c = np.tile(np.r_[base[:3], base[3] if len(base) > 3 else 1.0], (n, 1))
            if "COLOR_0" in a:
                vc = doc.accessor(a["COLOR_0"]).astype(np.float64)
                c[:, : vc.shape[1]] *= vc
            textured = _texture_uv(doc, mat, prim, images)
            image, uv = textured if textured is not None else (None, None)
            tri = idx.reshape(-1, 3)
            cut = float(mat.get("alphaCutoff", 0.5))
            strength = mat.get("extensions", {}).get("KHR_materials_emissive_strength", {})
            factor = np.asarray(mat.get("emissiveFactor", [0.0, 0.0, 0.0]), dtype=np.float64)
            glow = tuple(factor[:3] * float(strength.get("emissiveStrength", 1.0)))
            looks.append((start, n, c, uv, image, alpha_mode, cut, glow))
            names = _names(gm, prim)
            part = {}
            for k, t in enumerate(prim.get("targets", [])):
                name = names[k] if k < len(names) else f"target_{k}"
                slots[("mesh", node["mesh"], k)] = slots[("node", i, k)] = name
                if "POSITION" in t:
                    d = doc.accessor(t["POSITION"]).astype(np.float64)
                    if len(d) != n:
                        raise GltfError(
                            f"{doc.path}: {where}: morph target {name!r} has "
                            f"{len(d)} offsets for {n} vertices"
                        )
                    part[name] = np.einsum("vij,vj->vi", linear[:, :3, :3], d)
            pos.append(p)
            faces.append(tri.astype(np.int64) + start)
            owner.append(np.full(n, i))
            parts.append((start, n, part))
            skin_parts.append((start, n, weights))
            start += n
    if not pos:
        raise GltfError(f"{doc.path}: no triangle meshes to draw")
    tint, uvs = np.zeros((start, 4)), np.zeros((start, 2))
    colors = np.zeros((start, 3))
    rows = np.cumsum([0] + [len(f) for f in faces])
    scene_looks = []
    for k, (s, n, c, uv, image, mode, cut, glow) in enumerate(looks):
        tint[s : s + n] = c
        shown = c
        if image is not None and uv is not None:
            uvs[s : s + n] = uv
            shown = c * sample(image, uv)
        colors[s : s + n] = np.clip(shown[:, :3] + glow, 0.0, 1.0)
        scene_looks.append(
            Look(
                np.arange(rows[k], rows[k + 1]),
                None if image is None else uvs,
                tint,
                image,
                mode if mode in ("MASK", "BLEND") else "OPAQUE",
                cut,
                glow,
            )
        )
    targets: dict[str, np.ndarray] = {}
    for s, n, part in parts:
        for name, d in part.items():
            targets.setdefault(name, np.zeros((start, 3)))[s : s + n] = d
    skin_w: dict[int, np.ndarray] = {}
    for s, n, weights in skin_parts:
        for j, w in weights.items():
            skin_w.setdefault(j, np.zeros(start))[s : s + n] += w
    return Scene(
        doc,
        np.concatenate(pos),
        colors,
        np.concatenate(faces),
        targets,
        np.concatenate(owner),
        skin_w,
        world,
        slots,
        skipped,
        scene_looks,
    )


def _skin_matrices(
    doc: GltfDocument, skin: dict, prim: dict, world: dict, n: int
) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """Per-vertex blended skinning matrices at the bind pose, and each joint node's
    per-vertex weight."""
    joints = skin.get("joints", [])
    if "inverseBindMatrices" in skin:
        ibm = doc.accessor(skin["inverseBindMatrices"]).astype(np.float64).reshape(-1, 4, 4)
        ibm = np.transpose(ibm, (0, 2, 1))  # glTF matrices are column-major
    else:
        ibm = np.tile(np.eye(4), (len(joints), 1, 1))
    if len(ibm) < len(joints):
        raise GltfError(
            f"{doc.path}: a skin has {len(joints)} joints and {len(ibm)} inverse bind matrices"
        )
    mats = np.stack([world.get(j, np.eye(4)) @ ibm[k] for k, j in enumerate(joints)])
    a = prim["attributes"]
    blend = np.zeros((n, 4, 4))
    weights: dict[int, np.ndarray] = {}
    sets = [k for k in range(8) if f"JOINTS_{k}" in a and f"WEIGHTS_{k}" in a]
    if not sets:
        return np.broadcast_to(np.eye(4), (n, 4, 4)).copy(), {}
    total = np.zeros(n)
    for k in sets:
        jj = doc.accessor(a[f"JOINTS_{k}"]).astype(np.int64)
        ww = doc.accessor(a[f"WEIGHTS_{k}"]).astype(np.float64)
        if jj.size and jj.max() >= len(joints):
            raise GltfError(
                f"{doc.path}: JOINTS_{k} names joint {int(jj.max())} of a skin with {len(joints)}"
            )
        for c in range(jj.shape[1]):
            w = ww[:, c]
            blend += w[:, None, None] * mats[jj[:, c]]
            total += w
            for j in np.unique(jj[w > 0, c]):
                node = joints[int(j)]
                weights.setdefault(node, np.zeros(n))
                weights[node] += np.where(jj[:, c] == j, w, 0.0)
    bad = total <= 1e-8
    blend[bad] = np.eye(4)
    scale = np.where(bad, 1.0, total)
    blend[~bad] /= scale[~bad, None, None]
    for node in weights:
        weights[node] = weights[node] / scale
    return blend, weights
