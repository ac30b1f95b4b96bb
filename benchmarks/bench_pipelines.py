"""Latency of the three methods and the time of a whole ``stimuli build``, in one process.

Beside the paper's numbers (section 6): Blendshape 9 ms per frame, Faceware 24 ms per frame,
Interpolation 3–4 keyframes per second. Targets: Blendshape ≤ 0.05 ms per frame for all
four characters; Interpolation ≥ 24 keyframes per second (no inbetweening needed); the
build ≤ 60 s; ``stimuli check`` of the built set (about 180 stimuli) ≤ 30 s.
The alternative to the one-call ONNX Scan rollout is the same network called frame by frame.
Usage: python benchmarks/bench_pipelines.py [--skip-build]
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

from timing import best_of  # noqa: E402

from emostudy.protocol import load_protocol  # noqa: E402
from stimuli_gen.build.builder import build_stimuli  # noqa: E402
from stimuli_gen.build.check import check_stimuli  # noqa: E402
from stimuli_gen.humans.arkit import BlendshapeTrack  # noqa: E402
from stimuli_gen.humans.performance import generate  # noqa: E402
from stimuli_gen.humans.recordings import render_performance  # noqa: E402
from stimuli_gen.methods import Frame, Models, Take, make_method  # noqa: E402
from stimuli_gen.render.renderer import Renderer  # noqa: E402
from stimuli_gen.render.snapshots import face_input  # noqa: E402


def main() -> None:
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}; onnxruntime on the CPU, one thread"
    )
    models = Models()
    chars = [models.primary, *models.secondaries]
    perf = generate("02", "happiness")
    w24 = BlendshapeTrack(perf.weights, perf.fps).resample(24).weights
    n = len(w24)
    bs = make_method("blendshape", models)
    take24 = Take(w24, np.zeros((n, 68, 2)), lambda i: None, 24.0)

    def stepwise() -> None:
        bs.start()
        for w in w24:
            bs.step(Frame(w))

    t_bs = best_of(lambda: bs.run(take24), 7, warmup=True)
    t_step = best_of(stepwise, 3, warmup=True)
    print(
        f"Blendshape, 4 characters: {1000 * t_bs / n:.4f} ms per frame (one Scan call per "
        f"clip of {n} frames; target <= 0.05 ms; paper 9 ms)"
    )
    print(
        f"  step() per frame instead (as live): {1000 * t_step / n:.4f} ms per frame "
        f"(Scan is {t_step / t_bs:.1f}x faster)"
    )
    base = make_method("baseline", models, chars)
    take = Take(perf.weights, np.zeros((len(perf.weights), 68, 2)), lambda i: None, perf.fps)
    t_base = best_of(lambda: base.run(take), 7, warmup=True)
    print(
        f"Baseline (correspondence map), 4 characters: {1000 * t_base / n:.4f} ms per frame "
        f"(paper's Faceware 24 ms)"
    )
    # Interpolation from a 512² video frame to the four characters' controllers.
    frames, points = render_performance(
        type(perf)(**{**perf.__dict__, "weights": perf.weights[:12], "head": perf.head[:12]}),
        Renderer(512, samples=0),
    )
    interp = make_method("interpolation", models, chars)

    def one_keyframe(k: int = 6) -> None:
        interp.step(Frame(w24[k], points[k], face_input(frames[k], points[k])))

    t_key = best_of(one_keyframe, 20, warmup=True)
    print(
        f"Interpolation, image -> 4 characters: {1000 * t_key:.2f} ms per keyframe = "
        f"{1 / t_key:.0f} keyframes/s (target >= 24; paper 3-4 fps)"
    )
    if "--skip-build" in sys.argv:
        return
    protocol = load_protocol(ROOT / "protocols" / "mm23.yaml")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        build_stimuli(protocol, Path(tmp) / "warm", log=lambda _: None)  # makes recordings
        t1 = time.perf_counter()
        os.rename(Path(tmp) / ".warm-performances", Path(tmp) / ".stimuli-performances")
        build_stimuli(protocol, Path(tmp) / "stimuli", log=lambda _: None)
        t2 = time.perf_counter()
        build_stimuli(protocol, Path(tmp) / "stimuli", log=lambda _: None)
        t3 = time.perf_counter()
        checked = check_stimuli(Path(tmp) / "stimuli")["stimuli"]
        t4 = time.perf_counter()
    print(
        f"stimuli build, mm23 (84 character clips + 84 stills + 8 human clips/stills "
        f"+ practice), {os.cpu_count()} cores:"
    )
    print(f"  first build incl. generating 35 human recordings: {t1 - t0:.1f} s")
    print(f"  build with the recordings present: {t2 - t1:.1f} s (target <= 60 s)")
    print(f"  unchanged inputs (reuse): {t3 - t2:.2f} s")
    print(
        f"stimuli check of the built set ({len(checked)} stimuli, the workers started "
        f"included): {t4 - t3:.1f} s (target <= 30 s)"
    )


if __name__ == "__main__":
    main()
