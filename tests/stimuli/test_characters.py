"""Characters: rigs, stored assets (glTF round trip and validity), poses, foreign glTF."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import SHARED, _need

from emostudy.protocol import EMOTIONS
from stimuli_gen.characters.assets_io import BUILT, character
from stimuli_gen.characters.catalog import (
    ACTOR_IDS,
    CHARACTER_IDS,
    build_character,
    character_specs,
    face_params,
    prototype_weights,
    solve_pose,
)
from stimuli_gen.characters.face import build_face
from stimuli_gen.characters.gltf import GltfError, load_glb
from stimuli_gen.characters.gltf_write import save_glb
from stimuli_gen.characters.rig import Rig, RigError
from stimuli_gen.humans.arkit import ARKIT_52

ROOT = Path(__file__).resolve().parents[2]
VALIDATOR = ROOT / ".tools" / "node_modules" / "gltf-validator"


@pytest.fixture(scope="module")
def built():
    return {cid: character(cid) for cid in CHARACTER_IDS}


def test_rigs_differ_as_the_paper_needs(built):
    counts = {cid: len(ch.rig.names) for cid, ch in built.items()}
    assert 25 <= counts["nova"] <= 40
    assert len(set(counts.values())) == 4  # each its own count
    ranges = {cid: {(c.min, c.max) for c in ch.rig.controllers} for cid, ch in built.items()}
    assert (-1.0, 1.0) in ranges["tess"] and (0.0, 10.0) in ranges["bruno"]
    assert ranges["nova"] != ranges["bruno"]
    names = [set(ch.rig.names) for ch in built.values()]
    assert all(a != b for i, a in enumerate(names) for b in names[i + 1 :])


def test_rig_is_nonlinear_clamped_and_round_trips(built, tmp_path):
    rig = built["nova"].rig
    t1, _ = rig.evaluate({"smile_L": 0.2})
    t2, _ = rig.evaluate({"smile_L": 0.4})
    assert t2["smile_L"] == pytest.approx(0.6) and t1["smile_L"] == pytest.approx(0.3)
    over, _ = rig.evaluate({"smile_L": 5.0})  # controller clamped to range
    assert over["smile_L"] == 1.0
    _, joints = rig.evaluate({"jaw_open": 1.0, "smile_L": 1.0})
    assert joints["jaw"] == pytest.approx(0.42)
    with_jaw, _ = rig.evaluate({"jaw_open": 1.0, "smile_L": 1.0})
    assert with_jaw["stretch_L"] == pytest.approx(0.25)  # the corrective
    with pytest.raises(RigError, match="unknown controller"):
        rig.evaluate({"smirk": 1.0})
    rig.save(tmp_path / "rig.json")
    assert Rig.load(tmp_path / "rig.json").to_dict() == rig.to_dict()


def test_stored_assets_match_the_authored_data(built):
    """The committed .glb files are what the YAML builds (rebuild with `characters build`)."""
    specs = character_specs()
    for cid, ch in built.items():
        fresh = build_face(face_params(specs["characters"][cid]["face"]))
        assert np.array_equal(ch.mesh.positions, fresh.positions), cid
        assert list(ch.mesh.targets) == list(fresh.targets)
        assert all(np.array_equal(ch.mesh.targets[k], fresh.targets[k]) for k in fresh.targets)
        assert len(ch.mesh.faces) >= 5000
        assert set(ch.key_poses) == set(EMOTIONS) and set(ch.arkit_poses) == set(ARKIT_52)
    for aid in ACTOR_IDS:
        assert (BUILT / "actors" / f"actor_{aid}.glb").exists()


def test_glb_round_trip_is_exact(built, tmp_path):
    mesh = built["kip"].mesh
    out = save_glb(mesh, tmp_path / "kip.glb", "kip")
    back = load_glb(out)
    assert np.array_equal(back.positions, mesh.positions)
    assert np.array_equal(back.colors, mesh.colors) and np.array_equal(back.faces, mesh.faces)
    assert all(np.array_equal(back.targets[k], v) for k, v in mesh.targets.items())
    for k, j in mesh.joints.items():
        assert np.array_equal(back.joints[k].weights, j.weights)
        assert np.array_equal(back.joints[k].origin, j.origin)
    assert {k: list(v) for k, v in back.groups.items()} == {
        k: list(v) for k, v in mesh.groups.items()
    }
    assert save_glb(back, tmp_path / "again.glb", "kip").read_bytes() == out.read_bytes()


def test_glb_is_valid_for_the_khronos_validator(tmp_path):
    if not VALIDATOR.exists() or not shutil.which("node"):
        if os.environ.get("CI"):
            pytest.fail("the glTF validator is not installed (make tools)")
        pytest.skip("make tools installs the glTF validator")
    from stimuli_gen.build.export import _clips
    from stimuli_gen.characters.assets_io import character
    from stimuli_gen.characters.standard_gltf import arkit_head, save_standard_glb

    files = [BUILT / "characters" / cid / f"{cid}.glb" for cid in CHARACTER_IDS]
    ch = character("kip")  # an exported animation clip
    controls = np.linspace(ch.rig.lower, ch.rig.upper, 12)
    files.append(
        save_glb(
            ch.mesh,
            tmp_path / "clip.glb",
            "kip",
            extend=_clips(ch, [("clip", np.arange(12) / 24.0, controls)]),
        )
    )
    head = arkit_head("41")  # the ARKit head of the importer's proof, glTF and VRM
    files.append(save_standard_glb(head.mesh, tmp_path / "head.glb", "head", head.bones))
    files.append(
        save_standard_glb(
            head.mesh, tmp_path / "head.vrm", "head", head.bones, head.expressions, vrm="1.0"
        )
    )
    for f in files:
        proc = subprocess.run(
            ["node", str(ROOT / "scripts" / "validate_gltf.mjs"), str(f)],
            capture_output=True,
            text=True,
            check=True,
            timeout=120,
        )
        issues = json.loads(proc.stdout)["issues"]
        assert issues["numErrors"] == 0, (f, issues["messages"][:5])
        # The validator does not know VRM's extension (an info, not a warning).
        assert issues["numWarnings"] == 0, (f, issues["messages"][:5])


def test_bad_glb_files(tmp_path):
    (tmp_path / "x.glb").write_bytes(b"not a glb at all")
    with pytest.raises(GltfError, match="not a glTF file"):
        load_glb(tmp_path / "x.glb")
    with pytest.raises(GltfError, match="no such file"):
        load_glb(tmp_path / "none.glb")


def test_foreign_robot_loads_and_renders_angry():
    from stimuli_gen.characters.mesh import rotation
    from stimuli_gen.render.renderer import Renderer

    robot = load_glb(_need(SHARED / "fixtures" / "gltf" / "RobotExpressive.glb"))
    assert {"Angry", "Surprised", "Sad"} <= set(robot.targets)
    face = np.any(robot.targets["Angry"] != 0, axis=1)
    lo, hi = robot.positions[face].min(0), robot.positions[face].max(0)
    turn = rotation(np.array([0.0, 1.0, 0.0]), np.pi).T  # it faces -z; our camera looks at +z
    r = Renderer(128)
    imgs = [
        r.render(
            (((robot.pose({"Angry": w}) - (lo + hi) / 2) / np.max(hi - lo)) @ turn).astype(
                np.float32
            ),
            robot.colors,
            robot.faces,
        )
        for w in (0.0, 1.0)
    ]
    changed = np.any(imgs[0] != imgs[1], axis=2)
    assert changed.mean() > 0.01  # the brows and eyes moved
    assert (imgs[1] != r.background[0]).any()


def test_solved_pose_reproduces_a_representable_expression():
    ch = build_character("tess", solve=False)
    pose = solve_pose(ch.rig, {"smile_B": 0.7, "jaw": 0.21, "mouthOpen": 1.0})
    targets, joints = ch.rig.evaluate(pose)
    assert targets["smile_L"] == pytest.approx(0.7, abs=0.02)
    assert joints["jaw"] == pytest.approx(0.21, abs=0.01)


def test_prototypes_are_arkit_vectors():
    w = prototype_weights("happiness")
    assert w.shape == (52,) and w[ARKIT_52.index("mouthSmileLeft")] == 1.0
    assert not prototype_weights("neutral").any()
    assert np.all(prototype_weights("anger", 3.0) <= 1.0)


def test_every_prototype_uses_known_action_units():
    for emotion in EMOTIONS:
        assert prototype_weights(emotion).shape == (52,)


def test_the_skin_turns_the_jaw_and_eyes_as_our_joints_do():
    """A glTF viewer's skinning of our .glb (the bones turned) gives our own poses."""
    from stimuli_gen.characters.assets_io import character
    from stimuli_gen.characters.gltf import GltfDocument
    from stimuli_gen.characters.scene import read_scene

    ch = character("nova")
    doc = GltfDocument(BUILT / "characters" / "nova" / "nova.glb")
    nodes = {n["name"]: n for n in doc.json["nodes"]}
    for bone, joints in (
        ("jaw", {"jaw": 0.3}),
        ("eye_L", {"eyeYaw_L": 0.25}),
        ("head", {"headYaw": -0.2}),
    ):
        axis = ch.mesh.joints[next(iter(joints))].axis
        angle = next(iter(joints.values()))
        nodes[bone]["rotation"] = [*(np.sin(angle / 2) * axis), float(np.cos(angle / 2))]
        skinned = read_scene(doc).positions
        del nodes[bone]["rotation"]
        ours = ch.mesh.pose({}, joints)
        assert np.abs(skinned - ours).max() < 1e-5, bone
        assert np.abs(ours - ch.mesh.positions).max() > 0.05


def test_posing_by_slices_gives_the_same_bits_as_by_rows():
    """Supports that are a run of rows are used as slices (faster); the poses are the same
    bits as gathering the rows one by one (what the committed models were trained on)."""
    from stimuli_gen.characters.assets_io import character
    from stimuli_gen.characters.mesh import rotation

    ch = character("nova")
    rng = np.random.default_rng(3)
    for _ in range(5):
        c = rng.uniform(ch.rig.lower, ch.rig.upper)
        targets, joints = ch.rig.evaluate(c)
        m = ch.mesh
        p = m.positions.astype(np.float64)
        for name, t in m.targets.items():
            if targets.get(name):
                rows = np.flatnonzero(np.any(t != 0, axis=1))
                p[rows] += targets[name] * t[rows]
        for name, j in m.joints.items():
            if joints.get(name):
                rows = np.flatnonzero(j.weights != 0)
                q = p[rows]
                moved = (q - j.origin) @ rotation(j.axis, joints[name]).T + j.origin
                p[rows] = q + j.weights[rows, None] * (moved - q)
        assert np.array_equal(ch.pose(c), p.astype(np.float32))
    rows, weights = m._support("headYaw", m.joints["headYaw"].weights)
    assert isinstance(rows, slice) and np.array_equal(weights, m.joints["headYaw"].weights)
