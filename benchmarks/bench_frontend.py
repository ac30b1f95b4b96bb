"""The face-tracking front end and ``emostudy live``, per stage and end to end, one process.

Per-stage latency on a real face (Grace Hopper's portrait under a moving camera,
600 × 512): detection, landmarks (the mesh following the previous frame), blendshapes
(MediaPipe's blendshape network), each method's solution for one character, the render;
then frames per second of the whole live pipeline (preview and JPEG included) run as fast
as it goes, for each method. Beside the paper's numbers (section 6): Blendshape 9 ms per
frame, Faceware 24 ms, Interpolation 3–4 fps. The target: the Blendshape path keeps up
with 24 fps on 2 cores.
Usage: python benchmarks/bench_frontend.py
"""

from __future__ import annotations

import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from timing import best_of  # noqa: E402

from stimuli_gen.frontend.live import LivePipeline, run_live  # noqa: E402
from stimuli_gen.frontend.samples import real_face_clip  # noqa: E402

CHARACTER = "tess"
N_FRAMES = 96


def main() -> None:
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}; onnxruntime on the CPU, one thread per "
          "session (two for the face mesh); renders on llvmpipe")
    frames = real_face_clip(N_FRAMES)
    pipe = LivePipeline(CHARACTER, "blendshape", size=384)
    tracker, blendshapes = pipe.tracker, pipe.blendshapes
    frame = frames[10]
    (det,) = tracker.detect(frame)
    face = tracker.landmarks(frame, det)
    t_detect = best_of(lambda: tracker.detect(frame), 20, warmup=True)
    t_mesh = best_of(lambda: tracker.step(frame, face), 20, warmup=True)
    t_weights = best_of(lambda: blendshapes(face.points), 20, warmup=True)
    print(f"detect (BlazeFace, 128² letterbox):  {1000 * t_detect:6.2f} ms")
    print(f"landmarks (face mesh, 256² crop):     {1000 * t_mesh:6.2f} ms")
    print(f"blendshapes (MediaPipe's, 52 weights): {1000 * t_weights:5.2f} ms")
    w = blendshapes(face.points)
    for method in ("blendshape", "baseline", "interpolation"):
        p = pipe if method == "blendshape" else LivePipeline(CHARACTER, method, size=384)
        p.face = face

        def solve(p=p):
            return p.solve(frame, w)

        t = best_of(solve, 20, warmup=True)
        paper = {"blendshape": "paper 9 ms", "baseline": "paper's Faceware 24 ms",
                 "interpolation": "paper 3-4 fps"}[method]
        print(f"solution, {method:13s} ({CHARACTER}): {1000 * t:6.2f} ms  ({paper})")
    controls = pipe.controls
    for size in (384, 512):
        from stimuli_gen.render.renderer import Renderer
        r = Renderer(size, samples=0)
        t = best_of(lambda r=r: pipe.character.render(r, controls), 20, warmup=True)
        print(f"render {size}²:                          {1000 * t:6.2f} ms")
    print(f"end to end, {N_FRAMES} frames unpaced (track + weights + solution + render 384² "
          "+ preview + JPEG):")
    for method in ("blendshape", "baseline", "interpolation"):
        p = LivePipeline(CHARACTER, method, size=384)
        run_live(iter(frames[:8]), 24.0, p, paced=False)                     # warm-up
        t0 = time.perf_counter()
        stats = run_live(iter(frames), 24.0, p, paced=False)
        dt = time.perf_counter() - t0
        fps = stats.frames_shown / dt
        verdict = {"blendshape": f" (target >= 24: {'met' if fps >= 24 else 'NOT met'})",
                   "interpolation": " (paper 3-4 fps)"}.get(method, "")
        print(f"  {method:13s}: {fps:5.1f} frames/s{verdict}")


if __name__ == "__main__":
    main()
