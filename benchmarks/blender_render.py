"""Run inside Blender (``blender -b --factory-startup --python blender_render.py -- FILE.glb
ENGINE SIZE N``): import a character's .glb, frame its face from the front as the study
camera does, and print the seconds of each of N renders of SIZE² with ENGINE (after one
untimed), for ``benchmarks/bench_render.py``."""

import sys
import tempfile
import time

import bpy
import numpy

# Debian's Blender 3.4 importer calls numpy.bool, which Debian's numpy 1.24 no longer has.
if not hasattr(numpy, "bool"):
    numpy.bool = bool

glb, engine, size, n = sys.argv[sys.argv.index("--") + 1 :]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=glb)
scene = bpy.context.scene
cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
scene.collection.objects.link(cam)
scene.camera = cam
cam.location, cam.rotation_euler = (0.0, -3.0, 0.2), (1.5708, 0.0, 0.0)  # glTF +z is -y here
cam.data.angle = 0.5236  # 30°, as ours
sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
scene.collection.objects.link(sun)
scene.render.engine = engine
scene.render.resolution_x = scene.render.resolution_y = int(size)
scene.render.filepath = tempfile.mkdtemp() + "/frame.png"
bpy.ops.render.render(write_still=True)  # untimed
for _ in range(int(n)):
    t = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    print(f"EMOSTUDY_SECONDS {time.perf_counter() - t:.4f}")
