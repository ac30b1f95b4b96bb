"""``emostudy stimuli export-animation``: a built stimulus set as an animation dataset.

For every character stimulus of a folder (its ``curves/<id>.csv``, :mod:`curves`):

- ``--format csv``: the curves, checked against the character's rig: the 52 ARKit weights
  and the controller values at 24 fps;
- ``--format gltf``: ``<character>.glb``, each character once (standard glTF, a skin of
  head, jaw, lid and eye bones, :mod:`stimuli_gen.characters.gltf`) with one animation clip
  per stimulus, named by its id: its morph target weights and bone rotations per frame,
  from the rig's drivers, linear between frames. The clips play in three.js
  (``AnimationMixer``) and import in Blender as actions.

The output folder is written whole or not at all.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from emostudy.atomic import atomic_directory
from emostudy.errors import InputError
from emostudy.manifest import load_manifest
from emostudy.progress import Progress, track
from emostudy.vocabulary import HUMAN

__all__ = ["export_animation", "FORMATS"]

FORMATS = ("gltf", "csv")


def _quaternion(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """N unit quaternions (x, y, z, w) of turns by ``angle`` about ``axis``."""
    a = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    half = np.asarray(angle, dtype=np.float64)[:, None] / 2
    return np.c_[np.sin(half) * a, np.cos(half)]


def _multiply(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Quaternion products q ⊗ r (r applied first)."""
    x1, y1, z1, w1 = q.T
    x2, y2, z2, w2 = r.T
    return np.c_[
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
    ]


def animation_channels(ch, controls: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Per frame: the morph target weights (N × targets, the mesh's order) and each bone's
    rotation (N × 4 quaternions), from N controller vectors."""
    from stimuli_gen.characters.gltf_write import skin_of

    mesh = ch.mesh
    targets = np.zeros((len(controls), len(mesh.targets)))
    angles = {j: np.zeros(len(controls)) for j in mesh.joints}
    names = list(mesh.targets)
    for k, c in enumerate(controls):
        tw, ja = ch.rig.evaluate(c)
        for t, v in tw.items():
            targets[k, names.index(t)] = v
        for j, v in ja.items():
            angles[j][k] = v
    _, meta = skin_of(mesh)
    turns: dict[str, np.ndarray] = {}
    for j, joint in mesh.joints.items():  # the mesh's order: a bone's first joint first
        q = _quaternion(joint.axis, angles[j])
        bone = meta[j]["bone"]
        turns[bone] = q if bone not in turns else _multiply(q, turns[bone])
    return targets, turns


def _clips(ch, clips: list[tuple[str, np.ndarray, np.ndarray]]):
    """The ``extend`` of ``save_glb`` that adds one animation per (name, times, controls)."""

    def extend(gltf: dict, node_of: dict, add) -> None:
        gltf["animations"] = []
        for name, times, controls in clips:
            targets, turns = animation_channels(ch, controls)
            t = add(times.reshape(-1, 1), "SCALAR")
            samplers, channels = [], []
            if targets.shape[1]:
                samplers.append(
                    {
                        "input": t,
                        "output": add(targets.reshape(-1, 1), "SCALAR"),
                        "interpolation": "LINEAR",
                    }
                )
                channels.append({"sampler": 0, "target": {"node": 0, "path": "weights"}})
            for bone, q in turns.items():
                samplers.append({"input": t, "output": add(q, "VEC4"), "interpolation": "LINEAR"})
                channels.append(
                    {
                        "sampler": len(samplers) - 1,
                        "target": {"node": node_of[bone], "path": "rotation"},
                    }
                )
            gltf["animations"].append({"name": name, "samplers": samplers, "channels": channels})

    return extend


def export_animation(
    stimuli: str | Path, out: str | Path, fmt: str = "gltf", progress: Progress | None = None
) -> list[Path]:
    """Write the animation of every character stimulus of ``stimuli`` into ``out``."""
    from stimuli_gen.build.curves import read_curves
    from stimuli_gen.characters.assets_io import character
    from stimuli_gen.characters.gltf_write import save_glb

    if fmt not in FORMATS:
        raise InputError(f"--format {fmt!r}: one of {', '.join(FORMATS)}")
    stimuli, out = Path(stimuli), Path(out)
    manifest = load_manifest(stimuli, verify=True)
    entries = [e for e in manifest.stimuli if e.character != HUMAN]
    missing = [e.id for e in entries if not (stimuli / "curves" / f"{e.id}.csv").is_file()]
    if missing:
        raise InputError(
            f"{stimuli}: no curves/ for {len(missing)} stimuli ({missing[0]}, …): "
            "built before export-animation existed; build it again"
        )
    if out.resolve() == stimuli.resolve() or stimuli.resolve() in out.resolve().parents:
        raise InputError(f"--out {out}: must be outside the stimulus folder")
    written = []
    clips: dict[str, list] = {}
    with atomic_directory(out) as tmp:
        for e in track(entries, progress, "curves"):
            src = stimuli / "curves" / f"{e.id}.csv"
            curves = read_curves(src, e.character)
            if fmt == "csv":
                shutil.copyfile(src, tmp / f"{e.id}.csv")
                written.append(out / f"{e.id}.csv")
            else:
                clips.setdefault(e.character, []).append(
                    (e.id, curves.times - curves.times[0], curves.controls)
                )
        for cid, these in track(list(clips.items()), progress, "characters"):
            ch = character(cid)
            save_glb(ch.mesh, tmp / f"{cid}.glb", cid, extend=_clips(ch, these))
            written.append(out / f"{cid}.glb")
    return written
