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

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from timing import best_of  # noqa: E402

from stimuli_gen.frontend.live import LivePipeline, run_live  # noqa: E402
from stimuli_gen.frontend.samples import real_face_clip  # noqa: E402

CHARACTER = "tess"
N_FRAMES = 96
CAMERA_FPS = 30  # a webcam's rate
WINDOW_S = 10.0


def through_the_browser(method: str, frames) -> dict | None:
    """Frames per second that ``emostudy live --browser`` shows, fed by Chromium's fake
    camera (``frames`` looped at CAMERA_FPS); None when there is no browser to drive."""
    from emostudy.chromium import CHROMIUM, FAKE_CAMERA_FLAGS, launch_chromium
    from stimuli_gen.render.video import write_y4m
    from study_app.server import free_port

    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        return None
    if not Path(CHROMIUM).exists():
        return None
    with tempfile.TemporaryDirectory() as tmp:
        y4m = write_y4m(frames, Path(tmp) / "camera.y4m", CAMERA_FPS)
        port = free_port()
        url = f"http://127.0.0.1:{port}"
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "emostudy",
                "live",
                "--browser",
                "--character",
                CHARACTER,
                "--method",
                method,
                "--port",
                str(port),
                "--seconds",
                "120",
                "--size",
                "384",
            ],
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            with sync_playwright() as pw:
                ctx = launch_chromium(
                    pw,
                    Path(tmp) / "profile",
                    (*FAKE_CAMERA_FLAGS, f"--use-file-for-fake-video-capture={y4m}"),
                )
                page = ctx.new_page()
                deadline = time.monotonic() + 60
                while True:
                    try:
                        page.goto(url + "/")
                        break
                    except Exception:  # the server is still starting
                        if time.monotonic() > deadline or proc.poll() is not None:
                            err = proc.stderr.read() if proc.poll() is not None else ""
                            raise RuntimeError(
                                "emostudy live --browser did not start: " + err
                            ) from None
                        time.sleep(0.5)

                def stats() -> tuple[float, dict]:
                    got = json.loads(page.request.get(url + "/stats.json").text())
                    status = page.locator("#camera-status").inner_text()  # "camera: N frames sent"
                    got["sent"] = int(status.split()[1]) if status.startswith("camera:") else 0
                    return time.monotonic(), got

                t0, s0 = stats()
                while s0["frames_shown"] < 24:  # warm-up: models, JIT, camera
                    if time.monotonic() > deadline:
                        raise RuntimeError(f"no frames through the browser: {s0}")
                    time.sleep(0.25)
                    t0, s0 = stats()
                time.sleep(WINDOW_S)
                t1, s1 = stats()
                ctx.close()
        finally:
            proc.terminate()
            proc.wait(timeout=30)
    shown = s1["frames_shown"] - s0["frames_shown"]
    return {
        "fps": shown / (t1 - t0),
        "shown": shown,
        "sent_fps": (s1["sent"] - s0["sent"]) / (t1 - t0),
        "without_face": s1["frames_without_face"] - s0["frames_without_face"],
    }


def main() -> None:
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}; onnxruntime on the CPU, one thread per "
        "session (two for the face mesh); renders on llvmpipe"
    )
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
        paper = {
            "blendshape": "paper 9 ms",
            "baseline": "paper's Faceware 24 ms",
            "interpolation": "paper 3-4 fps",
        }[method]
        print(f"solution, {method:13s} ({CHARACTER}): {1000 * t:6.2f} ms  ({paper})")
    controls = pipe.controls
    for size in (384, 512):
        from stimuli_gen.render.renderer import Renderer

        r = Renderer(size, samples=0)
        t = best_of(lambda r=r: pipe.character.render(r, controls), 20, warmup=True)
        print(f"render {size}²:                          {1000 * t:6.2f} ms")
    print(
        f"end to end, {N_FRAMES} frames unpaced (track + weights + solution + render 384² "
        "+ preview + JPEG):"
    )
    unpaced = {}
    for method in ("blendshape", "baseline", "interpolation"):
        p = LivePipeline(CHARACTER, method, size=384)
        run_live(iter(frames[:8]), 24.0, p, paced=False)  # warm-up
        t0 = time.perf_counter()
        stats = run_live(iter(frames), 24.0, p, paced=False)
        dt = time.perf_counter() - t0
        fps = stats.frames_shown / dt
        verdict = {
            "blendshape": f" (target >= 24: {'met' if fps >= 24 else 'NOT met'})",
            "interpolation": " (paper 3-4 fps)",
        }.get(method, "")
        print(f"  {method:13s}: {fps:5.1f} frames/s{verdict}")
        unpaced[method] = fps
    print(
        f"through the browser (headless Chromium, fake camera at {CAMERA_FPS} fps, "
        f"{WINDOW_S:.0f} s after a warm-up; browser and server on the same cores):"
    )
    for method in ("blendshape", "baseline"):
        got = through_the_browser(method, frames)
        if got is None:
            print("  skipped: Debian's /usr/bin/chromium or Playwright is missing")
            break
        verdict = (
            f" (target >= 24: {'met' if got['fps'] >= 24 else 'NOT met'})"
            if method == "blendshape"
            else ""
        )
        print(
            f"  {method:13s}: {got['fps']:5.1f} frames/s, {got['fps'] / unpaced[method]:.2f}x "
            f"the unpaced pipeline's, {got['without_face']} of {got['shown']} without a "
            f"face, {got['sent_fps']:.1f} frames/s sent by the page{verdict}"
        )


if __name__ == "__main__":
    main()
