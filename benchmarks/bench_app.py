"""Submit latency and throughput of the study app under 100 concurrent bot participants.

Runs `emostudy serve` (gunicorn, 1 worker × 8 threads, SQLite WAL) and, for comparison, the
same app under waitress (4 threads), the server Flask's deployment docs list first. Two
loads per server, 100 bots each answering the first TRIALS trials:
  saturating — no pause between trials (every bot submits as fast as the server answers);
  paced      — 0.5–1.5 s per trial (a human takes 5–10 s; this is 5–10x denser than a lab).
Only 127.0.0.1; bounded by the trial count. Usage: python benchmarks/bench_app.py [TRIALS]
"""

from __future__ import annotations

import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emostudy.protocol import load_protocol  # noqa: E402
from stimuli_gen.render.cards import build_cards  # noqa: E402
from study_app.bots import run_bots  # noqa: E402
from study_app.server import ServerProcess  # noqa: E402

N_BOTS = 100
PROTOCOL = ROOT / "protocols" / "mm23.yaml"


def pct(values: list[float], q: float) -> float:
    v = sorted(values)
    return v[min(len(v) - 1, int(q * len(v)))]


def run(server: str, think: tuple[float, float], trials: int, stimuli: Path, work: Path):
    instance = work / f"{server}-{think[1]}"
    env = {"EMOSTUDY_PROTOCOL": str(PROTOCOL), "EMOSTUDY_STIMULI": str(stimuli),
           "EMOSTUDY_INSTANCE": str(instance)}
    command = None
    if server == "waitress":
        command = [sys.executable, "-m", "waitress", "--host=127.0.0.1", "--port={port}",
                   "--threads=4", "study_app.wsgi:app"]
    with ServerProcess(["--protocol", str(PROTOCOL), "--stimuli", str(stimuli)],
                       instance=instance, env=env, command=command) as srv:
        t0 = time.perf_counter()
        results = run_bots(srv.url, N_BOTS, seed=1, think_s=think, stop_after=trials,
                           patience=120.0)
        elapsed = time.perf_counter() - t0
    errors = [r.error for r in results if r.error]
    lat = [x for r in results for x in r.submit_ms]
    return {"server": server, "load": "paced" if think[1] else "saturating",
            "submits": len(lat), "per_s": len(lat) / elapsed, "p50": pct(lat, 0.5),
            "p99": pct(lat, 0.99), "errors": len(errors)}


def main() -> None:
    trials = int(sys.argv[1]) if len(sys.argv) > 1 else 30
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}; {N_BOTS} bots x {trials} trials each")
    try:
        import waitress  # noqa: F401
        servers = ["gunicorn", "waitress"]
    except ImportError:
        servers = ["gunicorn"]
        print("(waitress is not installed: pip install waitress to compare)")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        stimuli = build_cards(load_protocol(PROTOCOL), work / "stimuli", size=64)
        rows = [run(s, think, trials, stimuli, work)
                for s in servers for think in ((0.0, 0.0), (0.5, 1.5))]
    print(f"{'server':10} {'load':11} {'submits':>8} {'per s':>7} {'p50 ms':>8} {'p99 ms':>8}"
          f" {'errors':>6}")
    for r in rows:
        print(f"{r['server']:10} {r['load']:11} {r['submits']:8d} {r['per_s']:7.1f} "
              f"{r['p50']:8.1f} {r['p99']:8.1f} {r['errors']:6d}")
    by = {(r["server"], r["load"]): r for r in rows}
    if ("waitress", "saturating") in by:
        g, w = by[("gunicorn", "saturating")], by[("waitress", "saturating")]
        print(f"throughput gunicorn / waitress at saturation: {g['per_s'] / w['per_s']:.2f}x")
    paced = by[("gunicorn", "paced")]
    print(f"target p99 <= 50 ms at {N_BOTS} concurrent (paced): {paced['p99']:.1f} ms "
          f"-> {'met' if paced['p99'] <= 50 else 'NOT met'}")


if __name__ == "__main__":
    main()
