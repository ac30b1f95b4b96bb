"""Avatars as people bring them (issue 48): VRoid- and Ready Player Me-like files, compressed
as the web compresses them (glTF-Transform from npm), import as they come, keep their
textures, irises and brows, take the artist's expressions, and frame a head and neck."""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path

import numpy as np
import pytest

from stimuli_gen.characters.gltf import GltfDocument, GltfError
from stimuli_gen.characters.scene import read_scene

pytestmark = pytest.mark.usefixtures("no_library_left")

ROOT = Path(__file__).resolve().parents[2]
CLI = ROOT / ".tools" / "node_modules" / "@gltf-transform" / "cli" / "bin" / "cli.js"


@pytest.fixture(scope="module")
def avatars(tmp_path_factory):
    """{(kind, compression): path}: raw (uncompressed) and web-compressed files."""
    from stimuli_gen.characters.avatars import rpm_like, vroid_like, web_compressed

    if not CLI.exists():
        if os.environ.get("CI"):
            pytest.fail("glTF-Transform is not installed (make tools)")
        pytest.skip("make tools installs glTF-Transform")
    from stimuli_gen.characters.standard_gltf import arkit_head, save_standard_glb

    root = tmp_path_factory.mktemp("avatars")
    head = arkit_head("41", "suffix")  # as three.js' facecap.glb names them: eyeBlink_L
    files = {
        ("vroid", "raw"): vroid_like(root / "vroid.vrm"),
        ("rpm", "raw"): rpm_like(root / "rpm.glb"),
        ("head", "raw"): save_standard_glb(head.mesh, root / "head.glb", "head", head.bones),
    }
    for kind in ("vroid", "rpm", "head"):
        for how in ("meshopt", "draco"):
            files[kind, how] = web_compressed(
                files[kind, "raw"], root / f"{kind}_{how}.glb", how, CLI
            )
    return files


@pytest.fixture(scope="module")
def imported(avatars, tmp_path_factory):
    from stimuli_gen.characters.importer import import_character

    library = tmp_path_factory.mktemp("library")
    reports = {
        cid: import_character(avatars[kind, "meshopt"], cid, library)
        for cid, kind in (("vroidweb", "vroid"), ("rpmweb", "rpm"))
    }
    return library, reports


def _json(path: Path) -> dict:
    data = path.read_bytes()
    n = struct.unpack_from("<I", data, 12)[0]
    return json.loads(data[20 : 20 + n])


def test_compressed_files_decode_to_the_geometry_they_were_made_from(avatars):
    """meshopt (with quantisation and WebP) and Draco decode to the raw file's vertices,
    morph targets and skin, within the quantisation's step."""
    from scipy.spatial import cKDTree

    for kind in ("vroid", "rpm", "head"):
        raw = read_scene(GltfDocument(avatars[kind, "raw"]))
        tree = cKDTree(raw.positions)
        for how, extensions in (
            ("meshopt", {"EXT_meshopt_compression", "KHR_mesh_quantization", "EXT_texture_webp"}),
            ("draco", {"KHR_draco_mesh_compression", "EXT_texture_webp"}),
        ):
            if kind == "head":  # vertex colours, no texture to turn into WebP
                extensions = extensions - {"EXT_texture_webp"}
            assert extensions <= set(_json(avatars[kind, how])["extensionsRequired"]), how
            got = read_scene(GltfDocument(avatars[kind, how]))
            d, near = tree.query(got.positions)
            size = np.ptp(raw.positions, axis=0).max()
            assert d.max() < 2e-3 * size, (kind, how)
            assert set(got.targets) == set(raw.targets)
            # (Vertices at one place, as at the lips' corners, may differ in their targets:
            # the nearest is not always the same vertex.)
            worst = max(
                np.percentile(np.abs(got.targets[t] - raw.targets[t][near]).max(1), 99.5)
                for t in raw.targets
            )
            assert worst < 2e-3 * size, (kind, how)
            # WebP is lossy: the colours at the vertices stay within a few levels.
            assert np.median(np.abs(got.colors - raw.colors[near])) < 0.03, (kind, how)


def test_a_web_vroid_avatar_imports_with_its_own_expressions(imported):
    library, reports = imported
    r = reports["vroidweb"]
    # glTF-Transform drops the VRM extension: the expressions come from VRoid's names.
    assert r.emotions["happiness"] == "target 'Fcl_ALL_Joy'"
    assert r.emotions["anger"] == "target 'Fcl_ALL_Angry'"
    assert r.emotions["sadness"] == "target 'Fcl_ALL_Sorrow'"
    assert r.emotions["surprise"] == "target 'Fcl_ALL_Surprised'"
    assert r.emotions["fear"] == r.emotions["disgust"] == "FACS prototypes"
    assert set(r.visemes) == {f"Fcl_MTH_{v}" for v in "AIUEO"}
    assert not r.unmatched, r.text()
    assert r.bones["neck"] == "J_Bip_C_Neck" and r.bones["leftEye"] == "J_Adj_L_FaceEye"
    assert any("below the neck bone" in s for s in r.skipped)
    assert "Fcl_ALL_Joy" in (library / "vroidweb" / "poses.yaml").read_text()


def test_a_web_rpm_avatar_imports_with_its_visemes_and_no_jaw_bone(imported):
    _, reports = imported
    r = reports["rpmweb"]  # three bones (root and eyes): it crashed the writer once
    assert len(r.arkit) == 52 and "jaw" not in r.bones
    assert set(r.emotions.values()) == {"the rest pose", "FACS prototypes"}
    assert len(r.visemes) == 15 and r.visemes["viseme_aa"] == "aa"
    assert not r.unmatched, r.text()


def _render(library: Path, cid: str) -> tuple[np.ndarray, np.ndarray, object]:
    from stimuli_gen.characters.assets_io import character
    from stimuli_gen.characters.library import use_library
    from stimuli_gen.render.renderer import Camera, Renderer

    use_library(library)
    try:
        ch = character(cid)
    finally:
        use_library(None)
    image = Renderer(512).render(ch.mesh.positions, ch.mesh.colors, ch.mesh.faces)
    if os.environ.get("EMOSTUDY_KEEP_RENDERS"):
        from PIL import Image

        Image.fromarray(image).save(Path(os.environ["EMOSTUDY_KEEP_RENDERS"]) / f"{cid}.png")
    return image, Camera(512).project(ch.mesh.positions[ch.mesh.landmarks]), ch


def test_irises_brows_and_texture_detail_are_drawn(imported):
    """The blended irises and brows are there (they were white and missing), and the frame
    holds a head and neck, not shoulders (texture detail: the bake's own test below)."""
    library, _ = imported
    for cid in ("vroidweb", "rpmweb"):
        image, pts, ch = _render(library, cid)
        grey = image.astype(float).mean(2)
        for eye in (range(36, 42), range(42, 48)):
            x, y = pts[list(eye)].mean(0).round().astype(int)
            assert grey[y - 2 : y + 3, x - 2 : x + 3].mean() < 120, (cid, "iris")
        brow = pts[19].round().astype(int)
        cheek = pts[[41, 48]].mean(0).round().astype(int)  # between eye and mouth: skin
        below_brow = grey[brow[1] - 3 : brow[1] + 4, brow[0] - 3 : brow[0] + 4].min()
        assert below_brow < grey[cheek[1], cheek[0]] - 40, (cid, "brow")
        # No shoulders: the bottom rows of the frame are background at their sides.
        bottom = image[-40:, :100].astype(float)
        assert np.abs(bottom - image[0, 0]).max() < 10, cid


def test_landmarks_come_from_the_rig_when_the_tracker_finds_no_face(imported, monkeypatch):
    from stimuli_gen.characters.import_landmarks import landmark_vertices_of
    from stimuli_gen.frontend.tracker import FaceTracker
    from stimuli_gen.render.renderer import Camera

    library, _ = imported
    _, tracked, ch = _render(library, "vroidweb")
    monkeypatch.setattr(FaceTracker, "find", lambda self, image: None)
    vertices, source = landmark_vertices_of(ch)
    assert source.startswith("the parts its rig moves")
    placed = Camera(512).project(ch.mesh.positions[vertices])
    # Eyes, brows, nose and mouth where the tracker put them, within a few pixels.
    for part, tol in ((range(36, 48), 6), (range(48, 60), 8), (range(17, 27), 12)):
        err = np.linalg.norm(placed[list(part)] - tracked[list(part)], axis=1)
        assert np.median(err) < tol, (part, np.round(err, 1))


def _rewrite(src: Path, out: Path, change) -> Path:
    """``src`` (binary glTF) with its JSON changed by ``change(json)``, as ``out``."""
    from stimuli_gen.characters.gltf_write import glb_bytes

    data = src.read_bytes()
    n = struct.unpack_from("<I", data, 12)[0]
    js = json.loads(data[20 : 20 + n])
    change(js)
    out.write_bytes(glb_bytes(js, data[20 + n + 8 :]))
    return out


def test_ktx2_textures_use_their_fallback_or_are_named(avatars, tmp_path):
    """KTX2 (KHR_texture_basisu) is read through its PNG fallback; without one, the error
    names the texture and what would decode it."""
    src = avatars["rpm", "raw"]

    def fallback(js: dict) -> None:
        js["textures"][0]["extensions"] = {"KHR_texture_basisu": {"source": 0}}
        js["extensionsUsed"] = ["KHR_texture_basisu"]

    def only(js: dict) -> None:
        fallback(js)
        del js["textures"][0]["source"]
        js["extensionsRequired"] = ["KHR_texture_basisu"]

    same = read_scene(GltfDocument(_rewrite(src, tmp_path / "fallback.glb", fallback)))
    assert np.array_equal(same.colors, read_scene(GltfDocument(src)).colors)
    with pytest.raises(GltfError, match=r"textures\[0\] is KTX2.*no PNG or JPEG fallback"):
        read_scene(GltfDocument(_rewrite(src, tmp_path / "ktx2.glb", only)))


def test_texture_transforms_and_emissive_colour(avatars, tmp_path):
    """KHR_texture_transform moves the UVs a texture is sampled at; an emissive colour
    (times KHR_materials_emissive_strength) adds to the texture's."""
    from stimuli_gen.characters.bake import sample

    src = avatars["rpm", "raw"]
    plain = read_scene(GltfDocument(src))
    skin = plain.looks[0]

    def change(js: dict) -> None:
        mat = js["materials"][0]
        mat["pbrMetallicRoughness"]["baseColorTexture"]["extensions"] = {
            "KHR_texture_transform": {"scale": [2.0, 2.0], "offset": [0.25, 0.0]}
        }
        mat["emissiveFactor"] = [0.1, 0.0, 0.0]
        mat["extensions"] = {"KHR_materials_emissive_strength": {"emissiveStrength": 2.0}}

    moved = read_scene(GltfDocument(_rewrite(src, tmp_path / "moved.glb", change)))
    vs = np.unique(plain.faces[skin.faces])
    want = sample(skin.image, skin.uv[vs] * 2.0 + (0.25, 0.0))[:, :3] * skin.tint[vs, :3]
    want[:, 0] += 0.2
    assert np.allclose(moved.colors[vs], np.clip(want, 0, 1), atol=1e-6)

    def not_finite(js: dict) -> None:
        change(js)
        info = js["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"]
        info["extensions"]["KHR_texture_transform"]["offset"] = [float("nan"), 0.0]

    with pytest.raises(GltfError, match="TEXCOORD_0 .* is not finite"):
        read_scene(GltfDocument(_rewrite(src, tmp_path / "nan.glb", not_finite)))


def test_a_file_whose_every_triangle_is_transparent_is_named(avatars, tmp_path):
    from stimuli_gen.characters.importer import CharacterImportError, import_character

    def clear(js: dict) -> None:
        for mat in js["materials"]:
            mat["alphaMode"] = "MASK"
            mat["pbrMetallicRoughness"]["baseColorFactor"] = [1.0, 1.0, 1.0, 0.0]

    path = _rewrite(avatars["rpm", "raw"], tmp_path / "clear.glb", clear)
    with pytest.raises(CharacterImportError, match="nothing to draw: every triangle"):
        import_character(path, "clear", tmp_path / "lib")
    assert not (tmp_path / "lib" / "clear").exists()


def test_the_bake_draws_a_texture_to_the_pixel_and_cuts_what_its_alpha_cuts():
    """A quad of two triangles with a checkerboard texture: sampled at its four corners it
    is one colour; baked, the render shows the board; as MASK with a checkerboard alpha,
    the transparent squares are left out."""
    from stimuli_gen.characters.bake import Look, bake
    from stimuli_gen.characters.import_framing import compact
    from stimuli_gen.characters.mesh import Mesh
    from stimuli_gen.render.renderer import Camera, Renderer

    pos = np.array([[-1, -1, 0.5], [1, -1, 0.5], [1, 1, 0.5], [-1, 1, 0.5]], np.float32)
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], np.float64)
    quad = Mesh(pos, np.ones((4, 3), np.float32), np.array([[0, 1, 2], [0, 2, 3]], np.uint32))
    cells = (np.indices((64, 64)) // 8).sum(0) % 2  # 8 × 8 squares of 8 texels
    image = np.full((64, 64, 4), 255, np.uint8)
    image[..., :3] = np.where(cells[..., None] == 1, 230, 30)
    cam, r = Camera(512), Renderer(512)
    corners = cam.project(pos).round().astype(int)
    (x0, y0), (x1, y1) = corners.min(0) + 6, corners.max(0) - 6
    # What each pixel of the quad should show: the square its UV falls in.
    ys, xs = np.mgrid[y0:y1, x0:x1]
    u = (xs - corners[:, 0].min()) / np.ptp(corners[:, 0])
    v = (ys - corners[:, 1].min()) / np.ptp(corners[:, 1])
    want = (np.floor(u * 8) + np.floor(v * 8)) % 2 == 1

    def drawn(mode: str):
        look = Look(np.arange(2), uv, np.ones((4, 4)), image, mode)
        baked = compact(bake(quad, [look], cam.project)[0])  # as the importer does
        img = r.render(baked.positions, baked.colors, baked.faces).astype(float).mean(2)
        return baked, img[y0:y1, x0:x1]

    plain, _ = bake(quad, [Look(np.arange(2), uv, np.ones((4, 4)), image)], None)
    assert np.ptp(plain.colors) < 1e-9  # the corners alone: one colour
    baked, img = drawn("OPAQUE")
    light = img > img.mean()
    assert (light == want).mean() > 0.9
    image[..., 3] = np.where(cells == 1, 255, 0)
    _, img = drawn("MASK")
    background = abs(img - 255 * np.mean(r.background))
    assert ((background < 3) == ~want).mean() > 0.85


@pytest.mark.parametrize("how", ["meshopt", "draco"])
def test_corrupt_compressed_data_is_a_named_error(avatars, tmp_path, how):
    """Compressed streams overwritten with junk fail with the file and the view or
    primitive named, never a traceback from the decoder."""
    src = avatars["rpm", how]
    data = bytearray(src.read_bytes())
    n = struct.unpack_from("<I", data, 12)[0]
    js = json.loads(data[20 : 20 + n])
    start = 20 + n + 8
    if how == "meshopt":
        position = js["meshes"][0]["primitives"][0]["attributes"]["POSITION"]
        view = js["bufferViews"][js["accessors"][position]["bufferView"]]
        at = start + view["extensions"]["EXT_meshopt_compression"].get("byteOffset", 0)
    else:
        view = js["meshes"][0]["primitives"][0]["extensions"]["KHR_draco_mesh_compression"]
        at = start + js["bufferViews"][view["bufferView"]].get("byteOffset", 0)
    data[at : at + 64] = bytes(range(64))
    bad = tmp_path / f"bad_{how}.glb"
    bad.write_bytes(bytes(data))
    with pytest.raises(GltfError, match=rf"{bad}: .*(cannot decode|does not decode|declares)"):
        read_scene(GltfDocument(bad))
