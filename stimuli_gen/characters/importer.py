"""``emostudy characters import``: a user's glTF or VRM character → an entry of their library.

What it reads (:mod:`stimuli_gen.characters.scene` gathers the meshes at the bind pose):

- morph targets by name, matched to ARKit's 52 in every spelling (:mod:`names`), and VRM's
  expressions (0.x ``blendShapeGroups``, 1.0 ``expressions``);
- jaw and eye bones (VRM's humanoid bones, or nodes named so) as joints of our rig: the
  vertices that follow a bone turn about its position;
- the head (VRM's head bone, a node named ``head``, or the meshes that carry the targets),
  scaled and turned so that the face fills the study camera as our characters do, whatever
  the file's units and whichever way it faces.

What it writes, in ``LIBRARY/<id>/`` (whole or not at all; never in the installed package):
``<id>.glb`` (the framed mesh, our layout), ``rig.json`` (a controller per morph target,
0–1, and per bone rotation, with ranges), ``poses.yaml`` (the seven emotion key poses and the
ARKit setup poses the baseline needs, editable), ``landmarks.json`` (68 vertices: where the
face tracker finds the landmarks on a render, or our characters' layout when it finds no
face), ``visible.json``, ``character.yaml`` (what was matched, from which file) and
``preview.png`` (its seven key poses, to look at before training).

Emotion key poses come from ``--map``'s ``emotions``, else from the artist: VRM expressions
(happy, angry, sad, surprised), then targets named for an emotion, whole (VRoid's
``Fcl_ALL_Angry``, RobotExpressive's ``Angry``) or by face part (``Fcl_BRW_Angry`` +
``Fcl_EYE_Angry`` + ``Fcl_MTH_Angry``); only an emotion the file has none for comes from
the FACS prototypes through its ARKit setup poses (a rig with enough of them); the report
says which. Visemes (``viseme_aa``, ``Fcl_MTH_A``) are listed as such. A map file (YAML)::

    names: {Blink: eyeBlinkLeft}          # a target's name → the ARKit shape it is
    arkit: {jawOpen: {Surprised: 0.4}}    # setup poses, in the character's controllers
    emotions: {happiness: {Surprised: 0.3}, fear: {Surprised: 0.6, Sad: 0.5}}
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import yaml

from emostudy.atomic import atomic_directory, atomic_write_text
from emostudy.progress import Progress
from emostudy.vocabulary import HUMAN
from stimuli_gen.characters.bake import bake
from stimuli_gen.characters.gltf import GltfDocument
from stimuli_gen.characters.gltf_write import save_glb
from stimuli_gen.characters.import_framing import check_cost, compact, frame_head, framed_faces
from stimuli_gen.characters.import_landmarks import landmark_vertices_of
from stimuli_gen.characters.import_poses import (
    CharacterImportError,
    emotion_poses,
    poses_yaml,
    read_map,
    setup_poses,
)
from stimuli_gen.characters.mesh import Joint, Mesh
from stimuli_gen.characters.names import arkit_name, emotion_name, viseme_name
from stimuli_gen.characters.rig import Controller, Driver, Rig
from stimuli_gen.characters.scene import Scene, read_scene
from stimuli_gen.humans.arkit import ARKIT_52
from stimuli_gen.render.renderer import Camera

__all__ = ["import_character", "ImportReport", "CharacterImportError", "ID_PATTERN"]

ID_PATTERN = r"^[a-z][a-z0-9_]{0,31}$"
JAW_OPEN, EYE_YAW, EYE_PITCH = 0.3, 0.35, 0.25  # bone ranges (radians)
PROBE_TRIANGLES = 60_000


@dataclass
class ImportReport:
    id: str
    source: str
    targets: list[str]
    arkit: dict[str, list[str]]  # ARKit shape → the controllers of its pose
    unmatched: list[str]  # targets no ARKit shape, viseme or emotion, and in no key pose
    bones: dict[str, str]  # jaw/eye/head → node name
    emotions: dict[str, str]  # emotion → where its key pose came from
    framing: dict
    landmarks: str = ""
    skipped: list[str] = field(default_factory=list)
    vrm: str = ""
    visemes: dict[str, str] = field(default_factory=dict)  # target → viseme

    def text(self) -> str:
        missing = [a for a in ARKIT_52 if a not in self.arkit]
        lines = [
            f"{self.id}: from {self.source}" + (f" (VRM {self.vrm})" if self.vrm else ""),
            f"  morph targets: {len(self.targets)}; ARKit setup poses: {len(self.arkit)} of 52",
            f"  ARKit shapes with no setup pose ({len(missing)}): "
            f"{', '.join(missing) if missing else 'none'}",
            f"  visemes ({len(self.visemes)}): {', '.join(self.visemes) or 'none'}",
            f"  targets used for nothing ({len(self.unmatched)}): "
            f"{', '.join(self.unmatched) if self.unmatched else 'none'}",
            f"  bones: {', '.join(f'{k}={v}' for k, v in self.bones.items()) or 'none'}",
            "  emotion key poses: " + ", ".join(f"{e} from {s}" for e, s in self.emotions.items()),
            f"  framing: scale {self.framing['scale']:.4g}, facing "
            f"{self.framing['facing']}, head from {self.framing['head']}",
            f"  landmarks: {self.landmarks}",
        ]
        lines += [f"  left out: {s}" for s in self.skipped]
        return "\n".join(lines)


# -- VRM -----------------------------------------------------------------------------------------
def _vrm(doc: GltfDocument, scene: Scene) -> tuple[str, dict[str, int], dict[str, dict]]:
    """(version, humanoid bone → node, expression name → {target: weight})."""
    ext = doc.json.get("extensions", {})
    bones, expressions = {}, {}
    if "VRMC_vrm" in ext:
        v = ext["VRMC_vrm"]
        for name, b in v.get("humanoid", {}).get("humanBones", {}).items():
            if isinstance(b, dict) and "node" in b:
                bones[name] = int(b["node"])
        ex = v.get("expressions", {})
        for group in ("preset", "custom"):
            for name, e in (ex.get(group) or {}).items():
                binds: dict[str, float] = {}
                for bnd in e.get("morphTargetBinds", []):
                    t = scene.slots.get(("node", bnd.get("node"), bnd.get("index")))
                    if t is not None:
                        binds[t] = binds.get(t, 0.0) + float(bnd.get("weight", 1.0))
                expressions[name] = binds
        return "1.0", bones, expressions
    if "VRM" in ext:
        v = ext["VRM"]
        for b in v.get("humanoid", {}).get("humanBones", []):
            if "bone" in b and "node" in b:
                bones[b["bone"]] = int(b["node"])
        for g in v.get("blendShapeMaster", {}).get("blendShapeGroups", []):
            name = (
                g.get("presetName")
                if g.get("presetName") not in (None, "unknown")
                else g.get("name", "")
            )
            binds = {}
            for bnd in g.get("binds", []):
                t = scene.slots.get(("mesh", bnd.get("mesh"), bnd.get("index")))
                if t is not None:
                    binds[t] = binds.get(t, 0.0) + float(bnd.get("weight", 100)) / 100.0
            expressions[name] = binds
        return "0.x", bones, expressions
    return "", {}, {}


def _named_bones(doc: GltfDocument) -> dict[str, int]:
    """Head, neck, jaw and eye nodes found by name (for files without VRM's humanoid)."""
    out: dict[str, int] = {}
    rules = {
        "head": r"(^|[^a-z])head$",
        "neck": r"(^|[^a-z])neck$",
        "jaw": r"jaw",
        # LeftEye, Eye_L, L_eye, and VRoid's J_Adj_L_FaceEye
        "leftEye": r"(left[ _.]?eye|eye[ _.]?(left|l)$|^l[ _.]eye|_l_(face)?eye$)",
        "rightEye": r"(right[ _.]?eye|eye[ _.]?(right|r)$|^r[ _.]eye|_r_(face)?eye$)",
    }
    for i, node in enumerate(doc.json.get("nodes", [])):
        name = str(node.get("name", "")).lower().split(":")[-1]
        if "end" in name or "mesh" in node:
            continue
        for bone, pat in rules.items():
            if bone not in out and re.search(pat, name):
                out[bone] = i
    return out


# -- the rig --------------------------------------------------------------------------------------
def _joints(
    scene: Scene, bones: dict[str, int], frame: np.ndarray, targets: list[str]
) -> tuple[dict[str, Joint], list[Controller]]:
    """Jaw and eye bones → joints (rotations in the head frame) and their controllers."""
    joints: dict[str, Joint] = {}
    ctrls: list[Controller] = []

    def at(node: int) -> np.ndarray:
        return frame[:3, :3] @ scene.position(node) + frame[:3, 3]

    def add(name: str, node: int, axis, lo: float, hi: float) -> None:
        w = scene.bone_weights(node)
        if (w > 0).sum() < 3 or name in targets:
            return
        joints[name] = Joint(at(node), np.asarray(axis, dtype=float), w)
        ctrls.append(Controller(name, lo, hi, 0.0))

    if "jaw" in bones:
        add("jaw", bones["jaw"], (1.0, 0.0, 0.0), 0.0, JAW_OPEN)
    for side, bone in (("L", "leftEye"), ("R", "rightEye")):
        if bone in bones:
            add(f"eyeYaw_{side}", bones[bone], (0.0, 1.0, 0.0), -EYE_YAW, EYE_YAW)
            add(f"eyePitch_{side}", bones[bone], (1.0, 0.0, 0.0), -EYE_PITCH, EYE_PITCH)
    return joints, ctrls


def _bone_poses(joints: dict[str, Joint]) -> dict[str, dict[str, float]]:
    """ARKit setup poses that bones make: the jaw opens, the eyes look (pitch + is down)."""
    out: dict[str, dict[str, float]] = {}
    if "jaw" in joints:
        out["jawOpen"] = {"jaw": JAW_OPEN}
    for side, name in (("L", "Left"), ("R", "Right")):
        if f"eyeYaw_{side}" in joints:
            out_sign = 1.0 if side == "L" else -1.0  # the subject's left is +x
            out[f"eyeLookOut{name}"] = {f"eyeYaw_{side}": out_sign * EYE_YAW}
            out[f"eyeLookIn{name}"] = {f"eyeYaw_{side}": -out_sign * EYE_YAW}
        if f"eyePitch_{side}" in joints:
            out[f"eyeLookUp{name}"] = {f"eyePitch_{side}": -EYE_PITCH}
            out[f"eyeLookDown{name}"] = {f"eyePitch_{side}": EYE_PITCH}
    return out


def _check_arguments(cid: str, sex: str, facing: str | None) -> None:
    from stimuli_gen.characters.catalog import CHARACTER_IDS

    if not re.match(ID_PATTERN, cid) or cid in CHARACTER_IDS or cid == HUMAN:
        raise CharacterImportError(
            f"--id {cid!r}: an id is lower-case letters, digits and _ "
            f"(starting with a letter), and not one of ours "
            f"({', '.join(CHARACTER_IDS)}) or 'human'"
        )
    if sex not in ("female", "male"):
        raise CharacterImportError(f"--sex {sex!r}: female or male")
    if facing not in (None, "+z", "-z"):
        raise CharacterImportError(f"--facing {facing!r}: +z or -z")


def _head(
    scene: Scene, frame: np.ndarray, bones: dict[str, int], targets: list[str], cid: str
) -> tuple[Mesh, Rig]:
    """The mesh in the head frame, cropped to the study camera, and its rig: a controller
    per morph target (0–1) and per bone rotation."""
    lin, off = frame[:3, :3], frame[:3, 3]
    mesh = Mesh(
        (scene.positions @ lin.T + off).astype(np.float32),
        scene.colors.astype(np.float32),
        scene.faces.astype(np.uint32),
    )
    mesh.targets = {k: (v @ lin.T).astype(np.float32) for k, v in scene.targets.items()}
    joints, bone_ctrls = _joints(scene, bones, frame, targets)
    mesh.joints = joints
    neck = bones.get("neck")
    follows = scene.bone_weights(neck) >= 0.5 if neck is not None else None
    if follows is not None and follows.sum() < 4:
        follows = None  # a neck bone nothing follows: frame by the camera alone
    keep = framed_faces(mesh, follows)
    looks = [replace(look, faces=look.faces[keep[look.faces]]) for look in scene.looks]
    mesh = compact(bake(mesh, looks, Camera(512).project)[0])
    if not len(mesh.faces):
        raise CharacterImportError(
            f"{scene.doc.path}: nothing to draw: every triangle in the study camera's frame "
            "is transparent (alpha under its material's cut-off) or there is none"
        )
    cropped = int((~keep).sum())
    if cropped:
        below = "below the neck bone" if follows is not None else "below the head"
        scene.skipped.append(
            f"{cropped} triangles out of the study camera's frame (the body {below})"
        )
    controllers = [Controller(t, 0.0, 1.0, 0.0) for t in targets] + bone_ctrls
    drivers = [Driver(t, t, ((0.0, 0.0), (1.0, 1.0))) for t in targets]
    drivers += [Driver(c.name, c.name, ((c.min, c.min), (c.max, c.max))) for c in bone_ctrls]
    return mesh, Rig(cid, controllers, drivers, [], tuple(joints))


def _write_entry(
    folder: Path, ch, report: ImportReport, arkit_of: dict, sources: dict, path: Path
) -> None:
    """The library entry, whole or not at all (see the module docstring)."""
    check_cost(ch, path)
    from stimuli_gen.characters.visibility import find_visible, save_visibility
    from stimuli_gen.render.sheet import character_sheet

    cid, mesh = ch.id, ch.mesh
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    with atomic_directory(folder) as tmp:
        save_glb(mesh, tmp / f"{cid}.glb", cid)
        ch.rig.save(tmp / "rig.json")
        atomic_write_text(
            tmp / "poses.yaml", poses_yaml(cid, ch.key_poses, ch.arkit_poses, sources)
        )
        atomic_write_text(
            tmp / "landmarks.json",
            json.dumps(
                {
                    "schema": "emostudy.landmarks/1",
                    "vertices": mesh.landmarks.tolist(),
                    "source": report.landmarks,
                }
            )
            + "\n",
        )
        # Probe poses in proportion to the triangles (a baked avatar has many more than our
        # heads; each probe draws them all): at most 400 random and 100 corner poses.
        share = min(1.0, PROBE_TRIANGLES / max(len(mesh.faces), 1))
        ch.visible = find_visible(ch, n_random=int(400 * share), n_corners=int(100 * share))
        save_visibility(ch.visible, tmp / "visible.json")
        character_sheet(tmp / "preview.png", 192, [ch])  # to look at before training
        atomic_write_text(
            tmp / "character.yaml",
            yaml.safe_dump(
                {
                    "schema": "emostudy.character/1",
                    "id": cid,
                    "sex": ch.sex,
                    "source": {"file": path.name, "sha256": digest, "vrm": report.vrm or None},
                    "framing": {
                        k: (round(v, 6) if isinstance(v, float) else v)
                        for k, v in report.framing.items()
                    },
                    "matched": {
                        "arkit": {a: ts for a, ts in sorted(arkit_of.items())},
                        "visemes": report.visemes,
                        "unmatched": report.unmatched,
                        "bones": report.bones,
                        "emotions": sources,
                    },
                },
                sort_keys=False,
                allow_unicode=True,
            ),
        )


# -- the command ----------------------------------------------------------------------------------
def import_character(
    path: str | Path,
    cid: str,
    library: str | Path,
    sex: str = "female",
    map_path: str | Path | None = None,
    facing: str | None = None,
    progress: Progress | None = None,
) -> ImportReport:
    """Import ``path`` as character ``cid`` into ``library`` (see the module docstring)."""
    from stimuli_gen.characters.catalog import Character

    path = Path(path)
    _check_arguments(cid, sex, facing)
    mapping = read_map(Path(map_path) if map_path else None)
    doc = GltfDocument(path)
    scene = read_scene(doc)
    if not scene.targets:
        raise CharacterImportError(
            f"{path}: no morph targets: a character is driven through "
            "its blend shapes (add them in Blender: Shape Keys)"
        )
    if not any(np.any(d) for d in scene.targets.values()):
        raise CharacterImportError(
            f"{path}: its {len(scene.targets)} morph targets move no vertex (all offsets "
            "are 0): a character is driven through its blend shapes"
        )
    if not all(np.isfinite(d).all() for d in scene.targets.values()):
        raise CharacterImportError(f"{path}: a morph target has offsets that are not finite")
    targets = list(scene.targets)
    unknown = sorted(set(mapping["names"]) - set(targets))
    if unknown:
        more = ", …" if len(targets) > 10 else ""
        raise CharacterImportError(
            f"{map_path}: names: {unknown} are not morph targets of "
            f"{path} (it has {', '.join(targets[:10])}{more})"
        )
    with doc.checked():
        vrm, bones, vrm_ex = _vrm(doc, scene)
        for k, v in _named_bones(doc).items():
            bones.setdefault(k, v)
    frame, framing = frame_head(scene, bones.get("head"), facing, vrm)
    mesh, rig = _head(scene, frame, bones, targets, cid)
    arkit_of, arkit = setup_poses(rig, targets, vrm_ex, _bone_poses(mesh.joints), mapping, map_path)
    if (
        not arkit_of
        and not mapping["emotions"]
        and not mapping["arkit"]
        and not any(map(emotion_name, [*targets, *vrm_ex]))
    ):
        raise CharacterImportError(
            f"{path}: none of its {len(targets)} morph targets "
            f"({', '.join(targets[:8])}{', …' if len(targets) > 8 else ''})"
            " matches an ARKit shape or an emotion; name them in a map "
            "file (--map) under names: and emotions:"
        )
    emotions, sources = emotion_poses(rig, arkit, vrm_ex, targets, mapping["emotions"], map_path)
    arkit = {a: arkit[a] for a in ARKIT_52 if a in arkit}
    ch = Character(cid, "secondary", sex, None, mesh, rig, emotions, arkit)
    mesh.landmarks, lm_source = landmark_vertices_of(ch)
    setup = {a: arkit_of.get(a) or sorted(arkit[a]) for a in arkit}
    visemes = {t: vis for t in targets if (vis := viseme_name(t))}
    used = {c for pose in [*emotions.values(), *arkit.values()] for c in pose}
    report = ImportReport(
        cid,
        str(path),
        targets,
        setup,
        [
            t
            for t in targets
            if not (mapping["names"].get(t) or arkit_name(t) or emotion_name(t))
            and t not in visemes
            and t not in used
        ],
        {
            k: doc.json["nodes"][v].get("name", str(v))
            for k, v in bones.items()
            if k in ("head", "neck", "jaw", "leftEye", "rightEye")
        },
        sources,
        framing,
        lm_source,
        scene.skipped,
        vrm,
        visemes,
    )
    _write_entry(Path(library) / cid, ch, report, arkit_of, sources, path)
    return report
