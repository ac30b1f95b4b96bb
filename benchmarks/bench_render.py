"""Renderer speed: frames per second at 256² and 512², one 3.5 s clip, and the projected time
for the study's stimulus set (84 clips + 84 images of characters, plus the human clips).

The alternative a user would pick for offline rendering of glTF characters is Blender
(Debian's 3.4, headless, software GL as ours): the same .glb at 512², rendered by its
Workbench and EEVEE engines (``benchmarks/blender_render.py``), beside our frame. Without
``blender`` on the PATH that comparison is skipped, and said so.
Usage: python benchmarks/bench_render.py
"""

from __future__ import annotations

import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from stimuli_gen.characters.assets_io import actor, character  # noqa: E402
from stimuli_gen.characters.mesh import vertex_normals  # noqa: E402
from stimuli_gen.humans.performance import generate  # noqa: E402
from stimuli_gen.humans.recordings import render_performance  # noqa: E402
from stimuli_gen.render.renderer import Renderer  # noqa: E402
from stimuli_gen.render.video import encode_mp4  # noqa: E402

CLIP_FRAMES_24 = int(3.5 * 24)


def fps(size: int, samples: int = 4, n: int = 40, culled: bool = True) -> dict[str, float]:
    """Frames per second of nova; ``culled``: only the triangles the camera can see."""
    ch = character("nova")
    visible = ch.visible if culled else None
    r = Renderer(size, samples=samples)
    poses = [ch.key_poses[e] for e in ch.key_poses]
    r.render(ch.pose(poses[0]), ch.mesh.colors, ch.mesh.faces)  # warm-up
    t_pose = t_norm = t_draw = 0.0
    for k in range(n):
        t0 = time.perf_counter()
        pos = ch.pose(poses[k % len(poses)])
        t1 = time.perf_counter()
        nrm = vertex_normals(pos, ch.mesh.faces)
        t2 = time.perf_counter()
        r.render(pos, ch.mesh.colors, ch.mesh.faces, nrm, visible=visible)
        t3 = time.perf_counter()
        t_pose, t_norm, t_draw = t_pose + t1 - t0, t_norm + t2 - t1, t_draw + t3 - t2
    total = t_pose + t_norm + t_draw
    return {
        "fps": n / total,
        "pose_ms": 1000 * t_pose / n,
        "normals_ms": 1000 * t_norm / n,
        "draw_ms": 1000 * t_draw / n,
    }


def clip_seconds(size: int, samples: int) -> tuple[float, float]:
    """(render, encode) seconds of one 3.5 s human clip at 24 fps."""
    perf = generate("02", "happiness")
    keep = np.linspace(0, len(perf.weights) - 1, CLIP_FRAMES_24).round().astype(int)
    from dataclasses import replace

    perf = replace(perf, weights=perf.weights[keep], head=perf.head[keep], fps=24.0)
    r = Renderer(size, samples=samples)
    a = actor("02")
    t0 = time.perf_counter()
    frames, _ = render_performance(perf, r, a)
    t1 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        encode_mp4(frames, Path(tmp) / "clip.mp4", fps=24.0)
    return t1 - t0, time.perf_counter() - t1


def blender_seconds(engine: str, size: int = 512, n: int = 3) -> float | None:
    """The fastest of ``n`` Blender renders of nova's .glb (None without Blender)."""
    if shutil.which("blender") is None:
        return None
    glb = ROOT / "stimuli_gen" / "characters" / "assets" / "characters" / "nova" / "nova.glb"
    proc = subprocess.run(
        [
            "blender",
            "-b",
            "--factory-startup",
            "--python",
            str(ROOT / "benchmarks" / "blender_render.py"),
            "--",
            str(glb),
            engine,
            str(size),
            str(n),
        ],
        capture_output=True,
        text=True,
        timeout=900,
        check=True,
    )
    times = [
        float(line.split()[1])
        for line in proc.stdout.splitlines()
        if line.startswith("EMOSTUDY_SECONDS")
    ]
    if len(times) != n:
        raise RuntimeError(f"blender printed {len(times)} of {n} times:\n{proc.stdout[-2000:]}")
    return min(times)


def main() -> None:
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}; renderer: OpenGL 3.3 on Mesa llvmpipe (EGL)"
    )
    for samples in (4, 0):
        for size in (256, 512):
            f, every = fps(size, samples), fps(size, samples, culled=False)
            print(f"{size}², MSAA {samples}, every triangle: {every['fps']:6.1f} frames/s")
            print(
                f"{size}², MSAA {samples}, visible only:   {f['fps']:6.1f} frames/s  (pose "
                f"{f['pose_ms']:.1f} ms, normals {f['normals_ms']:.1f} ms, draw+readback "
                f"{f['draw_ms']:.1f} ms per frame)"
            )
    ours = fps(512, 4)["fps"]
    for engine, label in (("BLENDER_WORKBENCH", "Workbench"), ("BLENDER_EEVEE", "EEVEE")):
        sec = blender_seconds(engine)
        if sec is None:
            print(f"Blender {label}: not run (no blender on the PATH; make sysdeps installs it)")
            continue
        print(
            f"Blender 3.4 {label}, nova at 512²: {sec:.2f} s per frame; ours (MSAA 4) "
            f"{1 / ours:.3f} s: {sec * ours:.0f}x faster"
        )
    # mm23 needs 84 character clips + 7 human + 1 practice, and as many stills.
    n_clips = 84 + 7 + 1
    for samples in (4, 0):
        render_s, encode_s = clip_seconds(512, samples)
        clip = render_s + encode_s
        print(
            f"one 3.5 s clip at 512², 24 fps ({CLIP_FRAMES_24} frames), MSAA {samples}: "
            f"render {render_s:.2f} s + H.264 {encode_s:.2f} s = {clip:.2f} s"
        )
        est = n_clips * clip + n_clips * render_s / CLIP_FRAMES_24
        print(
            f"  {n_clips} such clips + {n_clips} stills in one process: ~{est:.0f} s "
            "(the build itself, <= 60 s on 2 cores, is bench_pipelines.py)"
        )


if __name__ == "__main__":
    main()
