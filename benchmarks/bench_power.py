"""Benchmark: ``emostudy power`` with the documented plan (500 simulated studies at each of
n = 8, 12, 16, 24), batched across studies, beside the one-at-a-time path a user would get
by looping ``run_plan`` over simulated raw tables (timed on 40 studies, per study).

Run: .venv/bin/python benchmarks/bench_power.py   (or `make bench`)
"""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path

from analysis.power import power_analysis
from analysis.simulate import PAPER_EFFECTS
from emostudy.parallel import default_workers
from emostudy.protocol import load_protocol

ROOT = Path(__file__).resolve().parents[1]
NS, SIMS = (8, 12, 16, 24), 500


def main() -> None:
    protocol = load_protocol(ROOT / "protocols" / "mm23.yaml")
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}; {default_workers()} worker processes"
    )
    t0 = time.perf_counter()
    power_analysis(protocol, PAPER_EFFECTS, NS, sims=SIMS, seed=0)
    batched = time.perf_counter() - t0
    studies = len(NS) * SIMS
    print(
        f"batched: {studies} simulated studies in {batched:.1f} s "
        f"({1000 * batched / studies:.1f} ms per study; target <= 60 s)"
    )
    t0 = time.perf_counter()
    power_analysis(protocol, PAPER_EFFECTS, NS, sims=10, seed=0, batch=False)
    per_study = (time.perf_counter() - t0) / (len(NS) * 10)
    print(
        f"one at a time (run_plan per raw table): {1000 * per_study:.0f} ms per study, "
        f"{per_study * studies:.0f} s for the plan; batched is "
        f"{per_study * studies / batched:.1f}x faster"
    )


if __name__ == "__main__":
    main()
