"""Bring your own character: ``characters import`` of glTF and VRM files, the library, the
methods driving an imported character, and the errors for files that cannot be used."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
import yaml

from emostudy.cli import main
from stimuli_gen.characters.gltf import GltfError
from stimuli_gen.characters.importer import CharacterImportError, import_character
from stimuli_gen.characters.library import use_library
from stimuli_gen.characters.names import arkit_name, emotion_name
from stimuli_gen.characters.standard_gltf import arkit_head, save_standard_glb

# No character library leaks in or out (use_library sets an environment variable).
pytestmark = pytest.mark.usefixtures("no_library_left")

SHARED = Path(__file__).resolve().parents[3] / "shared"
ROBOT = SHARED / "fixtures" / "gltf" / "RobotExpressive.glb"
ROBOT_MAP = {
    "emotions": {
        "happiness": {"Surprised": 0.35},
        "fear": {"Surprised": 0.7, "Sad": 0.6},
        "disgust": {"Angry": 0.6, "Sad": 0.4},
    },
    "arkit": {"browDownLeft": {"Angry": 0.5}, "browInnerUp": {"Sad": 0.8}},
}


def _robot() -> Path:
    if not ROBOT.is_file():
        pytest.skip(f"{ROBOT} is absent (the shared fixtures sit beside the project)")
    return ROBOT


@pytest.mark.parametrize(
    "name, arkit",
    [
        ("eyeBlinkLeft", "eyeBlinkLeft"),
        ("EyeBlinkLeft", "eyeBlinkLeft"),
        ("eyeBlink_L", "eyeBlinkLeft"),
        ("EyeBlink_R", "eyeBlinkRight"),
        ("blendShape1.mouthSmile_L", "mouthSmileLeft"),
        ("Head|JawOpen", "jawOpen"),
        ("mouth_smile_left", "mouthSmileLeft"),
        ("MouthSmile.L", "mouthSmileLeft"),
        ("A01_Brow_Inner_Up", "browInnerUp"),
        ("mouthLeft", "mouthLeft"),
        ("eyeBlinkL", "eyeBlinkLeft"),
        ("Angry", None),
        ("Fcl_ALL_Joy", None),
        ("foo", None),
    ],
)
def test_morph_target_names_in_the_spellings_users_have(name, arkit):
    assert arkit_name(name) == arkit


def test_emotion_names():
    assert [emotion_name(n) for n in ("Angry", "Sad", "Surprised", "Fcl_ALL_Joy", "blink")] == [
        "anger",
        "sadness",
        "surprise",
        "happiness",
        None,
    ]


def test_arkit_heads_import_with_every_shape_and_bone(heads):
    _, library, _, reports = heads
    for cid, r in reports.items():
        assert len(r.arkit) == 52 and not r.unmatched, r.text()
        assert r.bones == {
            "head": "Head",
            "jaw": "Jaw",
            "leftEye": "LeftEye",
            "rightEye": "RightEye",
        }
        # The artist's expressions first (the VRM files'), FACS prototypes for the rest.
        artist = {"happiness", "anger", "sadness", "surprise"} if r.vrm else set()
        for e, source in r.emotions.items():
            want = "VRM expression" if e in artist else "FACS prototypes"
            assert source.startswith("the rest pose" if e == "neutral" else want), r.text()
        assert r.landmarks.startswith("the face tracker")
        assert sorted(p.name for p in (library / cid).iterdir()) == sorted(
            [
                "character.yaml",
                f"{cid}.glb",
                "rig.json",
                "poses.yaml",
                "landmarks.json",
                "visible.json",
                "preview.png",
            ]
        )
    assert reports["head41"].vrm == "" and reports["head42"].vrm == "1.0"
    assert reports["head43"].vrm == "0.x"
    assert reports["head43"].framing["facing"] == "-z"  # VRM 0.x faces -Z
    assert reports["head41"].framing["facing"] == "+z"


def test_an_imported_head_is_framed_and_driven_like_ours(heads):
    from stimuli_gen.characters.assets_io import character
    from stimuli_gen.characters.landmarks import landmark_vertices
    from stimuli_gen.methods.baseline import Baseline
    from stimuli_gen.render.renderer import Camera

    _, library, _, _ = heads
    use_library(library)
    nova = character("nova")
    cam = Camera(512)
    ref = cam.project(nova.mesh.positions[landmark_vertices(nova.mesh)])
    for cid in ("head41", "head42", "head43"):
        ch = character(cid)
        pts = cam.project(ch.mesh.positions[landmark_vertices(ch.mesh)])
        # The face sits where ours does: eyes level and apart, mouth below, in frame.
        eyes_r, eyes_l = pts[36:42].mean(0), pts[42:48].mean(0)
        assert eyes_l[0] - eyes_r[0] > 60 and abs(eyes_l[1] - eyes_r[1]) < 5, cid
        assert pts[48:60, 1].mean() > eyes_r[1] + 60
        assert np.abs(pts.mean(0) - ref.mean(0)).max() < 60
        # The baseline drives it: a smile moves the mouth corners up and out.
        w = np.zeros(52)
        from stimuli_gen.humans.arkit import ARKIT_52

        w[ARKIT_52.index("mouthSmileLeft")] = w[ARKIT_52.index("mouthSmileRight")] = 1.0
        controls = Baseline(characters=[cid]).maps[cid].transform(w)
        moved = cam.project(ch.pose(controls)[landmark_vertices(ch.mesh)])
        assert moved[54, 0] - moved[48, 0] > pts[54, 0] - pts[48, 0] + 2  # wider
        assert moved[[48, 54], 1].mean() < pts[[48, 54], 1].mean() - 1  # corners up


def test_vrm_expressions_and_the_jaw_bone(heads):
    from stimuli_gen.characters.gltf import GltfDocument
    from stimuli_gen.characters.importer import _vrm
    from stimuli_gen.characters.scene import read_scene

    _, library, files, _ = heads
    for cid in ("head42", "head43"):
        doc = GltfDocument(files[cid])
        version, bones, expressions = _vrm(doc, read_scene(doc))
        assert {"head", "jaw", "leftEye", "rightEye"} <= set(bones)
        happy = expressions["happy" if version == "1.0" else "joy"]
        assert max(happy, key=happy.get).lower().startswith("mouthsmile"), happy
    rig = json.loads((library / "head42" / "rig.json").read_text())
    jaw = next(c for c in rig["controllers"] if c["name"] == "jaw")
    assert jaw["min"] == 0.0 and jaw["max"] > 0.2
    use_library(library)
    from stimuli_gen.characters.assets_io import character

    ch = character("head42")
    chin = ch.mesh.landmarks[8]
    assert ch.pose({"jaw": jaw["max"]})[chin, 1] < ch.pose({})[chin, 1] - 0.05  # opens


def test_robot_needs_a_map_and_then_imports(tmp_path):
    library = tmp_path / "lib"
    with pytest.raises(
        CharacterImportError, match="no key pose for fear, disgust, happiness.*--map"
    ):
        import_character(_robot(), "robot", library)
    assert not (library / "robot").exists()
    mp = tmp_path / "robot.yaml"
    mp.write_text(yaml.safe_dump(ROBOT_MAP))
    r = import_character(_robot(), "robot", library, map_path=mp)
    assert r.emotions["anger"] == "target 'Angry'" and r.emotions["fear"] == "the map file"
    assert r.framing["facing"] == "-z" and r.framing["head"] == "its head bone"
    assert set(r.arkit) == {"browDownLeft", "browInnerUp"}
    poses = yaml.safe_load((library / "robot" / "poses.yaml").read_text())
    assert poses["emotions"]["disgust"] == {"Angry": 0.6, "Sad": 0.4}


@pytest.mark.parametrize(
    "content, match",
    [
        ({"emotions": {"joy": {"Angry": 1}}}, "emotions.joy: not an emotion"),
        (
            {"emotions": {"fear": {"Smile": 1}}},
            r"emotions.fear: unknown controller\(s\) \['Smile'\]",
        ),
        ({"names": {"Angry": "mouthGrin"}}, "names.Angry: 'mouthGrin' is not an ARKit"),
        ({"names": {"Nope": "jawOpen"}}, r"names: \['Nope'\] are not morph targets"),
        ({"targets": {}}, "a map file has the keys names, arkit and emotions"),
        ({"arkit": {"jawOpen": [1, 2]}}, "arkit.jawOpen: give controller: value pairs"),
    ],
)
def test_bad_map_files_are_named(tmp_path, content, match):
    mp = tmp_path / "map.yaml"
    mp.write_text(yaml.safe_dump({**ROBOT_MAP, **content}))
    with pytest.raises(CharacterImportError, match=match):
        import_character(_robot(), "robot", tmp_path / "lib", map_path=mp)
    assert not (tmp_path / "lib" / "robot").exists()


def _glb(tmp_path: Path, names: list[str] | None) -> Path:
    h = arkit_head("44")
    mesh = h.mesh
    if names is not None:
        mesh.targets = dict(zip(names, list(mesh.targets.values())[: len(names)], strict=True))
    return save_standard_glb(mesh, tmp_path / "in.glb", "in", h.bones)


def test_bad_character_files_are_named_and_nothing_is_written(tmp_path, heads):
    library = tmp_path / "lib"
    cases = []
    (tmp_path / "notes.glb").write_text("these are my notes, not a model")
    cases.append((tmp_path / "notes.glb", GltfError, "not a glTF file"))
    cases.append(
        (_glb(tmp_path, []).rename(tmp_path / "none.glb"), CharacterImportError, "no morph targets")
    )
    cases.append(
        (
            _glb(tmp_path, ["foo", "bar", "baz"]).rename(tmp_path / "odd.glb"),
            CharacterImportError,
            r"none of its 3 morph targets \(foo, bar, baz\) matches",
        )
    )
    whole = heads[2]["head41"].read_bytes()
    (tmp_path / "cut.glb").write_bytes(whole[: len(whole) // 2])
    cases.append((tmp_path / "cut.glb", GltfError, "truncated"))
    # A header that claims the right length over a BIN chunk that was cut short.
    js_len = struct.unpack_from("<I", whole, 12)[0]
    bin_at = 20 + js_len
    cut = bytearray(whole[: bin_at + 8 + 1000])
    struct.pack_into("<I", cut, 8, len(cut))
    (tmp_path / "bin.glb").write_bytes(bytes(cut))
    cases.append((tmp_path / "bin.glb", GltfError, "truncated BIN chunk"))
    # JSON that names a skin the file does not have.
    n = struct.unpack_from("<I", whole, 12)[0]
    js = json.loads(whole[20 : 20 + n])
    js["nodes"][0]["skin"] = 7
    body = json.dumps(js).encode()
    body += b" " * (-len(body) % 4)
    rest = whole[20 + n :]
    (tmp_path / "skin.glb").write_bytes(
        struct.pack("<III", 0x46546C67, 2, 20 + len(body) + len(rest))
        + struct.pack("<II", len(body), 0x4E4F534A)
        + body
        + rest
    )
    cases.append((tmp_path / "skin.glb", GltfError, r"malformed glTF \(IndexError"))
    for path, kind, match in cases:
        with pytest.raises(kind, match=match) as err:
            import_character(path, "mine", library)
        assert str(path) in str(err.value), err.value
        assert not (library / "mine").exists()
    for bad_id in ("Nova", "nova", "human", "9lives", "a b"):
        with pytest.raises(CharacterImportError, match="--id"):
            import_character(heads[2]["head41"], bad_id, library)


def test_cli_import_prints_what_matched_and_errors_exit_2(tmp_path, capsys):
    library = tmp_path / "lib"
    assert (
        main(["characters", "import", str(_robot()), "--id", "robot", "--library", str(library)])
        == 2
    )
    assert "no key pose for fear" in capsys.readouterr().err
    mp = tmp_path / "m.yaml"
    mp.write_text(yaml.safe_dump(ROBOT_MAP))
    assert (
        main(
            [
                "characters",
                "import",
                str(_robot()),
                "--id",
                "robot",
                "--library",
                str(library),
                "--map",
                str(mp),
                "--sex",
                "male",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "ARKit setup poses: 2 of 52" in out and "anger from target 'Angry'" in out
    assert yaml.safe_load((library / "robot" / "character.yaml").read_text())["sex"] == "male"


def test_unknown_and_untrained_characters_are_clear(heads, tmp_path):
    from emostudy.errors import InputError
    from stimuli_gen.characters.assets_io import character
    from stimuli_gen.methods.models import Models

    with pytest.raises(InputError, match="no character library is in use"):
        character("head41")
    use_library(heads[1])
    with pytest.raises(InputError, match="not in the character library"):
        character("zed")
    with pytest.raises(
        InputError, match="imported but not trained; run `emostudy train --character head43"
    ):
        Models().adapt(np.zeros((1, len(character("nova").rig.names))), ["head43"])
    with pytest.raises(InputError, match="no such character library"):
        use_library(tmp_path / "absent")


def _as_gltf(glb: Path, out: Path, embed: bool, uri: str = "head.bin") -> Path:
    """The same file as glTF JSON: its buffer a data: URI, or a file beside it."""
    import base64

    data = glb.read_bytes()
    n = struct.unpack_from("<I", data, 12)[0]
    js = json.loads(data[20 : 20 + n])
    blob = data[20 + n + 8 :]
    if embed:
        js["buffers"][0]["uri"] = (
            "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
        )
    else:
        js["buffers"][0]["uri"] = uri
        (out.parent / "head.bin").write_bytes(blob)
    out.write_text(json.dumps(js))
    return out


def test_gltf_json_in_other_units_frames_the_same(heads, tmp_path):
    """A .gltf (embedded or beside a .bin) in centimetres imports framed as the .glb in
    metres; a buffer URI that leaves the folder is refused."""
    from stimuli_gen.characters.assets_io import character

    _, library, files, _ = heads
    h = arkit_head("41", "pascal")
    h.mesh.positions = h.mesh.positions * 100
    h.mesh.targets = {k: v * 100 for k, v in h.mesh.targets.items()}
    for b in h.bones:
        b.origin = b.origin * 100
    cm = save_standard_glb(h.mesh, tmp_path / "cm.glb", "cm", h.bones)
    lib = tmp_path / "lib"
    for cid, f in (
        ("embedded", _as_gltf(cm, tmp_path / "a.gltf", True)),
        ("beside", _as_gltf(cm, tmp_path / "b.gltf", False)),
    ):
        r = import_character(f, cid, lib, sex="male")
        assert r.framing["scale"] == pytest.approx(heads[3]["head41"].framing["scale"] / 100)
    use_library(lib)
    a = character("beside").mesh.positions
    use_library(library)
    b = character("head41").mesh.positions
    assert np.abs(a - b).max() < 1e-4
    with pytest.raises(GltfError, match="must be a file beside the .gltf"):
        import_character(_as_gltf(cm, tmp_path / "c.gltf", False, uri="../etc/passwd"), "evil", lib)
    assert not (lib / "evil").exists()


def test_unknown_extensions_are_refused_and_cut_out_parts_are_kept(heads, tmp_path):
    """A file that needs an extension we do not decode is refused by name; a MASK material
    keeps the triangles its texture keeps."""
    import base64
    import io

    from PIL import Image

    from stimuli_gen.characters.gltf import GltfDocument
    from stimuli_gen.characters.scene import read_scene

    glb = heads[2]["head41"]
    data = glb.read_bytes()
    n = struct.unpack_from("<I", data, 12)[0]
    js = json.loads(data[20 : 20 + n])
    blob = data[20 + n + 8 :]

    def write(name: str, doc: dict) -> Path:
        doc = json.loads(json.dumps(doc))
        doc["buffers"][0]["uri"] = (
            "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
        )
        (tmp_path / name).write_text(json.dumps(doc))
        return tmp_path / name

    instanced = dict(
        js,
        extensionsRequired=["EXT_mesh_gpu_instancing"],
        extensionsUsed=["EXT_mesh_gpu_instancing"],
    )
    with pytest.raises(GltfError, match="needs EXT_mesh_gpu_instancing, which this reader"):
        import_character(write("instanced.gltf", instanced), "instanced", tmp_path / "lib")
    assert not (tmp_path / "lib" / "instanced").exists()
    # A MASK material whose texture is transparent on its left half (u < 0.5).
    rgba = np.zeros((4, 4, 4), np.uint8)
    rgba[:, :, :3] = 200
    rgba[:, 2:, 3] = 255
    png = io.BytesIO()
    Image.fromarray(rgba).save(png, format="PNG")
    doc = json.loads(json.dumps(js))
    prim = doc["meshes"][0]["primitives"][0]
    pos = GltfDocument(glb).accessor(prim["attributes"]["POSITION"])
    u = (pos[:, 0] > 0).astype(np.float32) * 0.5 + 0.25  # left of the face: u < 0.5
    uv = np.c_[u, np.full(len(u), 0.5, np.float32)].astype(np.float32)
    extra = uv.tobytes()
    doc["buffers"].append(
        {
            "byteLength": len(extra),
            "uri": "data:application/octet-stream;base64," + base64.b64encode(extra).decode(),
        }
    )
    doc["bufferViews"].append({"buffer": 1, "byteOffset": 0, "byteLength": len(extra)})
    doc["accessors"].append(
        {
            "bufferView": len(doc["bufferViews"]) - 1,
            "componentType": 5126,
            "count": len(u),
            "type": "VEC2",
        }
    )
    prim["attributes"]["TEXCOORD_0"] = len(doc["accessors"]) - 1
    doc["images"] = [{"uri": "data:image/png;base64," + base64.b64encode(png.getvalue()).decode()}]
    doc["textures"] = [{"source": 0}]
    doc["materials"][0].update(
        alphaMode="MASK",
        pbrMetallicRoughness={"baseColorTexture": {"index": 0}, "baseColorFactor": [1, 1, 1, 1]},
    )
    scene = read_scene(GltfDocument(write("mask.gltf", doc)))
    mesh = scene.mesh()
    kept = mesh.positions[mesh.faces].mean(1)
    full = read_scene(GltfDocument(glb))
    assert len(scene.faces) == len(full.faces)  # read whole, cut when drawn
    assert 0.3 < len(mesh.faces) / len(full.faces) < 0.7
    assert (kept[:, 0] > -0.05).all()  # only the right half is drawn
    # The texture (200 of 255) darkens the vertex colours: texel × COLOR_0.
    drawn = np.unique(mesh.faces)
    assert np.allclose(mesh.colors[drawn], full.colors[drawn] * 200 / 255, atol=1e-6)


def test_a_body_below_the_frame_is_left_out(tmp_path):
    r = import_character(_robot(), "robot", tmp_path / "lib", map_path=_robot_map(tmp_path))
    cut = [s for s in r.skipped if "out of the study camera's frame" in s]
    assert cut, r.skipped
    from stimuli_gen.characters.gltf import load_glb

    mesh = load_glb(tmp_path / "lib" / "robot" / "robot.glb")
    assert mesh.positions[:, 1].min() > -2.6 - 2.0  # only what touches the frame


def _robot_map(tmp_path: Path) -> Path:
    mp = tmp_path / "robot.yaml"
    mp.write_text(yaml.safe_dump(ROBOT_MAP))
    return mp
