"""Renderer speed: frames per second at 256² and 512², one 3.5 s clip, and the projected time
for the study's stimulus set (84 clips + 84 images of characters, plus the human clips).

The alternative a user would pick for offline rendering of glTF characters is Blender's
EEVEE/Cycles; it is not on this machine (no GPU, no Blender package), so this prints our own
figures only. Usage: python benchmarks/bench_render.py
"""

from __future__ import annotations

import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from stimuli_gen.assets_io import actor, character  # noqa: E402
from stimuli_gen.mesh import vertex_normals  # noqa: E402
from stimuli_gen.performance import generate  # noqa: E402
from stimuli_gen.recordings import render_performance  # noqa: E402
from stimuli_gen.render import Renderer  # noqa: E402
from stimuli_gen.video import encode_mp4  # noqa: E402

CLIP_FRAMES_24 = int(3.5 * 24)


def fps(size: int, n: int = 40) -> dict[str, float]:
    ch = character("nova")
    r = Renderer(size)
    poses = [ch.key_poses[e] for e in ch.key_poses]
    r.render(ch.pose(poses[0]), ch.mesh.colors, ch.mesh.faces)          # warm-up
    t_pose = t_norm = t_draw = 0.0
    for k in range(n):
        t0 = time.perf_counter()
        pos = ch.pose(poses[k % len(poses)])
        t1 = time.perf_counter()
        nrm = vertex_normals(pos, ch.mesh.faces)
        t2 = time.perf_counter()
        r.render(pos, ch.mesh.colors, ch.mesh.faces, nrm)
        t3 = time.perf_counter()
        t_pose, t_norm, t_draw = t_pose + t1 - t0, t_norm + t2 - t1, t_draw + t3 - t2
    total = t_pose + t_norm + t_draw
    return {"fps": n / total, "pose_ms": 1000 * t_pose / n, "normals_ms": 1000 * t_norm / n,
            "draw_ms": 1000 * t_draw / n}


def clip_seconds(size: int) -> tuple[float, float]:
    """(render, encode) seconds of one 3.5 s human clip at 24 fps."""
    perf = generate("02", "happiness")
    keep = np.linspace(0, len(perf.weights) - 1, CLIP_FRAMES_24).round().astype(int)
    from dataclasses import replace
    perf = replace(perf, weights=perf.weights[keep], head=perf.head[keep], fps=24.0)
    r = Renderer(size)
    a = actor("02")
    t0 = time.perf_counter()
    frames, _ = render_performance(perf, r, a)
    t1 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        encode_mp4(frames, Path(tmp) / "clip.mp4", fps=24.0)
    return t1 - t0, time.perf_counter() - t1


def main() -> None:
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}; renderer: OpenGL 3.3 on Mesa llvmpipe (EGL)")
    for size in (256, 512):
        f = fps(size)
        print(f"{size}²: {f['fps']:6.1f} frames/s  (pose {f['pose_ms']:.1f} ms, normals "
              f"{f['normals_ms']:.1f} ms, draw+readback {f['draw_ms']:.1f} ms per frame)")
    render_s, encode_s = clip_seconds(512)
    clip = render_s + encode_s
    print(f"one 3.5 s clip at 512², 24 fps ({CLIP_FRAMES_24} frames): render {render_s:.2f} s"
          f" + H.264 {encode_s:.2f} s = {clip:.2f} s")
    n_clips = 84 + 28          # 4 characters x 3 methods x 7 emotions, + 4 actors x 7
    est = n_clips * clip + (84 + 28) * clip / CLIP_FRAMES_24
    print(f"stimulus set ({n_clips} clips + {n_clips} images) in one process: ~{est:.0f} s "
          f"(target <= 90 s on 2 cores) -> {'met' if est <= 90 else 'NOT met'}")


if __name__ == "__main__":
    main()
