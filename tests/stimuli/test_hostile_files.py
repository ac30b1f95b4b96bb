"""Character files are hostile input too (issue 47): crafted glTF that crashed the reader,
read files outside it or ran for minutes gets a one-line error naming the file and what is
wrong, exit 2, and nothing in the library; and a fuzzer mutates a real file's JSON."""

from __future__ import annotations

import base64
import copy
import json
import os
import struct
from pathlib import Path

import numpy as np
import pytest
from conftest import FUZZ
from hypothesis import given
from hypothesis import strategies as st

from emostudy.cli import main
from emostudy.errors import InputError
from stimuli_gen.characters.gltf import GltfDocument


@pytest.fixture(scope="module")
def head(tmp_path_factory) -> tuple[dict, bytes]:
    """Our ARKit head as glTF JSON and its binary buffer."""
    from stimuli_gen.characters.standard_gltf import arkit_head, save_standard_glb

    h = arkit_head("41", "pascal")
    glb = save_standard_glb(h.mesh, tmp_path_factory.mktemp("head") / "h.glb", "h", h.bones)
    data = glb.read_bytes()
    n = struct.unpack_from("<I", data, 12)[0]
    return json.loads(data[20 : 20 + n]), data[20 + n + 8 :]


def _write(folder: Path, js: dict, blob: bytes, uri: str = "head.bin") -> Path:
    js = copy.deepcopy(js)
    if js.get("buffers") and isinstance(js["buffers"][0], dict):
        js["buffers"][0]["uri"] = uri
    (folder / "head.bin").write_bytes(blob)
    path = folder / "head.gltf"
    path.write_text(json.dumps(js))
    return path


def _sparse(js: dict) -> dict:
    return next(a for a in js["accessors"] if "sparse" in a)


def _no_targets_move(js: dict) -> None:
    for t in js["meshes"][0]["primitives"][0]["targets"]:
        acc = js["accessors"][t["POSITION"]]
        acc.pop("sparse", None)
        acc.pop("bufferView", None)


CRAFTED = {
    # each: what is done to the file, and what the error says
    "negative byteStride": (
        lambda js: js["bufferViews"][0].update(byteStride=-1_000_000),
        "byteStride must be a whole number",
    ),
    "asset is a number": (lambda js: js.update(asset=5), "'asset' must be an object"),
    "buffers of numbers": (
        lambda js: js.update(buffers=[5]),
        "'buffers' must be a list of objects",
    ),
    "a NaN node matrix": (
        lambda js: js["nodes"][0].update(matrix=[float("nan")] * 16),
        "its transform is not finite",
    ),
    "a sparse count of 10^11": (
        lambda js: _sparse(js)["sparse"].update(count=10**11),
        "sparse.count must be a whole number",
    ),
    "a negative accessor offset": (
        lambda js: js["accessors"][0].update(byteOffset=-64),
        "byteOffset must be a whole number",
    ),
    "morph targets that move nothing": (_no_targets_move, "move no vertex"),
}


@pytest.mark.parametrize("case", list(CRAFTED))
def test_crafted_files_are_named_errors(head, tmp_path, capsys, case):
    js, blob = head
    js = copy.deepcopy(js)
    change, message = CRAFTED[case]
    change(js)
    path = _write(tmp_path, js, blob)
    lib = tmp_path / "lib"
    assert main(["characters", "import", str(path), "--id", "evil", "--library", str(lib)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and message in err, err
    assert len(err.strip().splitlines()) == 1  # one line, no traceback
    assert not (lib / "evil").exists()


def test_buffers_beside_the_file_are_files_not_links_devices_or_outside(head, tmp_path):
    js, blob = head
    cases = {
        "link.bin": lambda p: p.symlink_to("/etc/passwd"),
        "zero.bin": lambda p: p.symlink_to("/dev/zero"),
        "fifo.bin": lambda p: os.mkfifo(p),  # reading one would wait for ever
    }
    for name, make in cases.items():
        make(tmp_path / name)
        path = _write(tmp_path, js, blob, uri=name)
        with pytest.raises(InputError, match="symbolic link|not a regular file"):
            GltfDocument(path)
    for uri in ("head\u0000.bin", "../head.bin", "/etc/passwd", "file:///etc/passwd"):
        with pytest.raises(InputError, match="must be a file beside the .gltf"):
            GltfDocument(_write(tmp_path, js, blob, uri=uri))


def test_files_and_json_over_their_budget_are_refused_before_reading(head, tmp_path, monkeypatch):
    from stimuli_gen.characters import gltf

    js, blob = head
    path = _write(tmp_path, js, blob)
    monkeypatch.setattr(gltf, "MAX_JSON_BYTES", 1000)
    with pytest.raises(InputError, match="its JSON has .* more than"):
        GltfDocument(path)
    monkeypatch.setattr(gltf, "MAX_JSON_BYTES", 64 * 2**20)
    monkeypatch.setattr(gltf, "MAX_FILE_BYTES", len(blob) - 1)
    with pytest.raises(InputError, match="head.bin'.* more than"):
        GltfDocument(path)


def test_a_texture_that_declares_a_huge_image_is_refused(head, tmp_path):
    """A 50,000 × 50,000 PNG header (a few bytes) is refused before it is decoded."""
    import zlib

    from stimuli_gen.characters.scene import read_scene

    def chunk(kind: bytes, data: bytes) -> bytes:
        crc = zlib.crc32(kind + data) & 0xFFFFFFFF
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc)

    png = (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", 50_000, 50_000, 8, 2, 0, 0, 0))
        + chunk(b"IDAT", zlib.compress(b"\x00" * 100))
        + chunk(b"IEND", b"")
    )
    js, blob = head
    js = copy.deepcopy(js)
    prim = js["meshes"][0]["primitives"][0]
    n = js["accessors"][prim["attributes"]["POSITION"]]["count"]
    js["accessors"].append({"componentType": 5126, "count": n, "type": "VEC2"})
    prim["attributes"]["TEXCOORD_0"] = len(js["accessors"]) - 1
    js["images"] = [{"uri": "data:image/png;base64," + base64.b64encode(png).decode()}]
    js["textures"] = [{"source": 0}]
    js["materials"] = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]
    prim["material"] = 0
    with pytest.raises(InputError, match="declares more pixels than"):
        read_scene(GltfDocument(_write(tmp_path, js, blob)))


def test_stacked_copies_of_a_mesh_are_refused_before_rendering(tmp_path, capsys):
    """2,000 nodes that draw one triangle (a 70 KB file) covered the frame 440 times over and
    the visibility pass ran past 120 s."""
    import yaml

    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32).tobytes()
    moved = np.full((3, 3), 0.1, np.float32).tobytes()
    data = pts + np.array([0, 1, 2], np.uint32).tobytes() + moved
    js = {
        "asset": {"version": "2.0"},
        "buffers": [
            {
                "byteLength": len(data),
                "uri": "data:application/octet-stream;base64," + base64.b64encode(data).decode(),
            }
        ],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 36},
            {"buffer": 0, "byteOffset": 36, "byteLength": 12},
            {"buffer": 0, "byteOffset": 48, "byteLength": 36},
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"},
            {"bufferView": 1, "componentType": 5125, "count": 3, "type": "SCALAR"},
            {"bufferView": 2, "componentType": 5126, "count": 3, "type": "VEC3"},
        ],
        "meshes": [
            {
                "primitives": [
                    {"attributes": {"POSITION": 0}, "indices": 1, "targets": [{"POSITION": 2}]}
                ],
                "extras": {"targetNames": ["jawOpen"]},
            }
        ],
        "nodes": [{"mesh": 0} for _ in range(2000)],
    }
    path = tmp_path / "stack.gltf"
    path.write_text(json.dumps(js))
    emotions = ["anger", "sadness", "fear", "disgust", "happiness", "surprise"]
    mp = tmp_path / "map.yaml"
    mp.write_text(yaml.safe_dump({"emotions": {e: {"jawOpen": 0.5} for e in emotions}}))
    lib = tmp_path / "lib"
    argv = ["characters", "import", str(path), "--id", "stack", "--library", str(lib)]
    assert main([*argv, "--map", str(mp)]) == 2
    assert "cover the study frame 440 times over" in capsys.readouterr().err
    assert not (lib / "stack").exists()


# -- a fuzzer over a real file's JSON --------------------------------------------------------------
_VALUES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**40), max_value=2**40),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.lists(st.integers(min_value=-3, max_value=3), max_size=4),
    st.dictionaries(st.text(max_size=4), st.integers(), max_size=2),
)


def _paths(node, prefix=()):
    """Every (key path) in the JSON tree, the lists' first few items only."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield (*prefix, k)
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node[:3]):
            yield (*prefix, i)
            yield from _paths(v, (*prefix, i))


def _mutated(js: dict, paths: list, data, least: int, most: int) -> dict:
    """A copy of ``js`` with ``least`` … ``most`` values at ``paths`` replaced by anything
    JSON can hold."""
    js = copy.deepcopy(js)
    for _ in range(data.draw(st.integers(least, most))):
        where = data.draw(st.sampled_from(paths))
        node = js
        try:
            for k in where[:-1]:
                node = node[k]
            node[where[-1]] = data.draw(_VALUES)
        except (KeyError, IndexError, TypeError):
            continue  # an earlier mutation replaced the way there
    return js


@FUZZ
@given(data=st.data())
def test_mutated_files_read_or_fail_with_a_named_error(head, tmp_path, data):
    """Up to three values anywhere in the JSON replaced by anything JSON can hold: the file
    reads, or the reader says what is wrong (an InputError); nothing else escapes."""
    from stimuli_gen.characters.scene import read_scene

    js, blob = head
    js = _mutated(js, list(_paths(js)), data, 1, 3)
    path = _write(tmp_path, js, blob)
    try:
        read_scene(GltfDocument(path))
    except InputError as exc:
        assert str(path) in str(exc)


@pytest.fixture(scope="module")
def web_avatar(tmp_path_factory) -> dict[str, tuple[dict, bytes]]:
    """The Ready Player Me-like avatar compressed as the web does (meshopt + WebP, and
    Draco): each as its glTF JSON and binary buffer."""
    from stimuli_gen.characters.avatars import rpm_like, web_compressed

    cli = Path(__file__).resolve().parents[2] / ".tools/node_modules/@gltf-transform/cli/bin/cli.js"
    if not cli.exists():
        if os.environ.get("CI"):
            pytest.fail("glTF-Transform is not installed (make tools)")
        pytest.skip("make tools installs glTF-Transform")
    folder = tmp_path_factory.mktemp("web")
    raw = rpm_like(folder / "rpm.glb")
    out = {}
    for how in ("meshopt", "draco"):
        data = web_compressed(raw, folder / f"{how}.glb", how, cli).read_bytes()
        n = struct.unpack_from("<I", data, 12)[0]
        out[how] = json.loads(data[20 : 20 + n]), data[20 + n + 8 :]
    return out


@FUZZ
@given(data=st.data(), how=st.sampled_from(["meshopt", "draco"]))
def test_mutated_compressed_files_read_or_fail_with_a_named_error(web_avatar, tmp_path, data, how):
    """The compression's JSON (the meshopt views, the Draco extension, their accessors)
    given other values, or bytes of the compressed streams overwritten: the decoders are
    handed nothing that crashes them; the file reads, or the error names it."""
    from stimuli_gen.characters.gltf_write import glb_bytes
    from stimuli_gen.characters.scene import read_scene

    js, blob = web_avatar[how]
    paths = [
        p
        for p in _paths(js)
        if p[0] in ("bufferViews", "accessors") or (p[0] == "meshes" and "extensions" in p)
    ]
    js = _mutated(js, paths, data, 0, 2)
    raw = bytearray(blob)
    for _ in range(data.draw(st.integers(0, 8))):
        at = data.draw(st.integers(0, len(raw) - 1))
        raw[at] = data.draw(st.integers(0, 255))
    path = tmp_path / f"{how}.glb"
    try:
        path.write_bytes(glb_bytes(js, bytes(raw)))
    except (TypeError, ValueError):
        return  # the mutation is not JSON that can be written (NaN keys and the like)
    try:
        read_scene(GltfDocument(path))
    except InputError as exc:
        assert str(path) in str(exc)
