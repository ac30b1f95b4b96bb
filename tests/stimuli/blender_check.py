"""Run inside Blender (``blender -b --factory-startup --python blender_check.py -- FILE.glb DUMP``):
import an exported .glb with Blender's own glTF importer, play each animation clip to its
last frame and print, as one JSON line, how far the evaluated mesh moved; its last frame's
vertices go to ``DUMP-<clip>.npy`` (read by tests/stimuli/test_viewers.py)."""

import json
import sys

import bpy
import numpy

# Debian's Blender 3.4 importer still writes numpy.bool, which numpy 1.24 removed.
numpy.bool = bool

path, dump = sys.argv[sys.argv.index("--") + 1 :][:2]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=path)
scene = bpy.context.scene
armature = next(o for o in bpy.data.objects if o.type == "ARMATURE")
mesh = next(o for o in bpy.data.objects if o.type == "MESH")
keys = mesh.data.shape_keys


def positions() -> numpy.ndarray:
    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = mesh.evaluated_get(depsgraph)
    m = evaluated.to_mesh()
    out = numpy.empty(len(m.vertices) * 3)
    m.vertices.foreach_get("co", out)
    evaluated.to_mesh_clear()
    return out.reshape(-1, 3)


result = {
    "bones": [b.name for b in armature.data.bones],
    "shape_keys": len(keys.key_blocks) if keys else 0,
    "clips": {},
}
clips = sorted({a.name.rsplit("_", 1)[0] for a in bpy.data.actions})
for clip in clips:
    for track in list(armature.animation_data.nla_tracks) + (
        list(keys.animation_data.nla_tracks) if keys and keys.animation_data else []
    ):
        track.mute = True  # play one clip alone
    arm_action = bpy.data.actions[f"{clip}_{armature.name}"]
    armature.animation_data.action = arm_action
    if keys and keys.animation_data:
        keys.animation_data.action = bpy.data.actions.get(f"{clip}_{mesh.name}")
    start, end = (int(round(f)) for f in arm_action.frame_range)
    scene.frame_set(start)
    first = positions()
    scene.frame_set(end)
    last = positions()
    result["clips"][clip] = {"frames": [start, end], "moved": float(numpy.abs(last - first).max())}
    # World space, glTF's axes (Blender turns +Y up into +Z up on import).
    world = numpy.array(mesh.matrix_world)
    w = last @ world[:3, :3].T + world[:3, 3]
    numpy.save(f"{dump}-{clip}.npy", numpy.c_[w[:, 0], w[:, 2], -w[:, 1]])
print("RESULT " + json.dumps(result))
