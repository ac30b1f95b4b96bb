"""Submit latency and throughput of the study app under 100 concurrent bot participants.

Runs the app under gunicorn as `emostudy serve` does (gthread, one worker per core × 16
threads, each worker on a listening socket of its own, at most 2 requests running per
worker, SQLite WAL with
full fsync; from `study_app.wsgi` so that gunicorn's access log gives the server's own time
per request) and, for comparison, under waitress (4 threads), the server Flask's deployment
docs list first. Loads, 100 bots each answering the first TRIALS trials:
  saturating — no pause between trials (every bot submits as fast as the server answers);
  paced      — 0.5–1.5 s per trial (a human takes 5–10 s; this is 5–10x denser than a lab),
               all 100 arriving at once ("burst") or over 5 s ("ramp");
  the ramp again with 1 worker process (the default is one per core).
The bots run in this process, on the same 2 cores. "server p99" is the POST's time inside
gunicorn (access log %(D)s, written to /dev/shm where it exists: `emostudy serve` keeps no
access log, and this one should not share the disk with the fsyncs it times): what the
bots' own scheduling adds is the difference.
"fsync p99" is this disk's: a probe thread appends 4 KiB to a file in the same folder and
fsyncs it every 50 ms during the run (every stored answer waits for one fsync). "busiest"
is the share of the answers that the busiest worker served (50 % is an even spread).
"Write lock held" is measured apart, in this process with Flask's test client and one
participant at a time: how long a consent and a submit hold the database's write lock,
which every submit of every worker waits for. "Storing an answer" times the app's two
ways of storing one (its transaction, and the one statement that most answers take),
alone and beside a thread running Python, as the other request of a worker may be.
Only 127.0.0.1; bounded by the trial count. Usage: python benchmarks/bench_app.py [TRIALS]
"""

from __future__ import annotations

import os
import platform
import sys
import tempfile
import threading
import time
from collections import Counter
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


class FsyncProbe:
    """Samples the disk's fsync latency (ms) in a thread until the ``with`` block ends."""

    def __init__(self, folder: Path, every_s: float = 0.05):
        self.path, self.every_s, self.ms = folder / "fsync-probe.bin", every_s, []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
        try:
            while not self._stop.wait(self.every_s):
                os.write(fd, b"\0" * 4096)
                t = time.perf_counter()
                os.fsync(fd)
                self.ms.append(1000 * (time.perf_counter() - t))
        finally:
            os.close(fd)
            self.path.unlink(missing_ok=True)

    def __enter__(self) -> FsyncProbe:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()


def lock_held(
    stimuli: Path, work: Path, participants: int = 40, trials: int = 5
) -> dict[str, float]:
    """Median ms the write lock is held, per request kind (``POST /consent``, ...)."""
    import contextlib

    from flask import has_request_context, request

    from study_app import db_engine
    from study_app.app import create_app
    from study_app.bot_http import Page

    held: dict[str, list[float]] = {}
    lock = db_engine.sqlite_lock

    @contextlib.contextmanager
    def timed(engine, write: bool = False):
        with lock(engine, write):
            t = time.perf_counter()
            yield
            if write and has_request_context():
                held.setdefault(f"{request.method} /{request.path.split('/')[1]}", []).append(
                    1000 * (time.perf_counter() - t)
                )

    db_engine.sqlite_lock = timed
    try:
        app = create_app(PROTOCOL, stimuli, instance_path=work / "lock-held")
        for _ in range(participants):
            c = app.test_client()
            page = Page(c.get("/consent").get_data(as_text=True))
            c.post("/consent", data={"csrf_token": page.hidden["csrf_token"], "decision": "agree"})
            page = Page(c.get("/trial").get_data(as_text=True))
            trial = page.trial
            for _ in range(trials):
                ack = c.post(
                    "/trial",
                    headers={"Accept": "application/json"},
                    data={
                        "csrf_token": page.hidden["csrf_token"],
                        "trial_index": trial["index"],
                        "response_expression": "anger",
                        "intensity": 5,
                        "appeal": 4,
                        "rt_ms": 1000,
                    },
                ).get_json()
                trial = ack["next"]
    finally:
        db_engine.sqlite_lock = lock
    return {kind: pct(ms[3:], 0.5) for kind, ms in held.items()}


def lookup_cost(work: Path, calls: int = 3000) -> dict[str, float]:
    """Thread CPU (µs) of one participant lookup by token, the read every participant
    request makes: ``db.FirstRow`` (the app's) and the same SELECT through
    ``db.reading`` and SQLAlchemy's execution (the usual way)."""
    import sqlalchemy as sa

    from study_app import db

    (work / "lookup").mkdir(exist_ok=True)
    engine = db.make_engine(db.default_url(work / "lookup"))
    db.create_tables(engine)
    pt = db.participants
    order = "[" + ",".join(['"nova-blendshape-anger-a02-video"'] * 92) + "]"
    with db.writing(engine) as conn:
        conn.execute(
            pt.insert(),
            [
                dict(
                    code=f"P{k}",
                    token=f"t{k}",
                    state="active",
                    language="en",
                    trial_order=order,
                    created_at="x",
                    last_seen_at="x",
                )
                for k in range(200)
            ],
        )
    stmt = sa.select(pt).where(pt.c.token == sa.bindparam("token"))
    first = db.FirstRow(stmt)

    def through_sqlalchemy(token: str):
        with db.reading(engine) as conn:
            return conn.execute(stmt, {"token": token}).first()

    out = {}
    for name, fn in (
        ("FirstRow", lambda t: first(engine, token=t)),
        ("SQLAlchemy", through_sqlalchemy),
    ):
        for k in range(200):  # warm: compile, connect
            fn(f"t{k}")
        t0 = time.thread_time()
        for k in range(calls):
            fn(f"t{k % 200}")
        out[name] = 1e6 * (time.thread_time() - t0) / calls
    engine.dispose()
    return out


def beside_a_busy_thread(work: Path, answers: int = 300) -> dict[str, tuple[float, float]]:
    """(p50, p99) ms of storing one answer, as the app's transaction (BEGIN, SELECT, INSERT,
    UPDATE, COMMIT) and as its one statement (`db.OneStatement`), while another thread
    of the process runs Python: what a request holding the write lock meets when the
    other request of its worker is busy."""
    import sqlalchemy as sa

    from study_app import db
    from study_app import participant as pp

    (work / "busy").mkdir(exist_ok=True)
    engine = db.make_engine(db.default_url(work / "busy"))
    db.create_tables(engine)
    with db.writing(engine) as conn:
        conn.execute(
            db.participants.insert(),
            [
                dict(
                    code="P",
                    token="t",
                    state="active",
                    language="en",
                    trial_order="[]",
                    n_trials=10**6,
                    created_at="x",
                    last_seen_at="x",
                )
            ],
        )
    values = {
        "stimulus_id": "s",
        "practice": False,
        "role": "primary",
        "character": "nova",
        "method": "blendshape",
        "emotion": "anger",
        "actor": "02",
        "kind": "video",
        "answered_at": "x",
        "catch_id": None,
        "response_expression": "anger",
        "intensity": 5,
        "appeal": 4,
        "rt_ms": 1000.0,
        "video_started_ms": None,
        "playback_events": None,
        "playback_error": False,
    }

    def transaction(index: int) -> None:
        with db.writing(engine) as conn:
            row = conn.execute(pp._PARTICIPANT_FOR_UPDATE, {"pid": 1}).first()
            conn.execute(
                pp._INSERT_RESPONSE,
                {"participant_id": 1, "presented_at": "x", "trial_index": index, **values},
            )
            conn.execute(pp._ADVANCE, {"pid": row.id, "next_index": index + 1, "now": "x"})

    def one_statement(index: int) -> None:
        assert pp._ANSWER_NOW(engine, pid=1, trial_index=index, **values) == 1

    stop = threading.Event()

    def busy() -> None:
        while not stop.is_set():
            sum(range(1000))

    out, index = {}, 0
    for busy_too in (False, True):
        thread = threading.Thread(target=busy, daemon=True)
        if busy_too:
            thread.start()
        for name, store in (("transaction", transaction), ("one statement", one_statement)):
            ms = []
            for _ in range(answers):
                t = time.perf_counter()
                store(index)
                ms.append(1000 * (time.perf_counter() - t))
                index += 1
            out[f"{name}{', beside a busy thread' if busy_too else ', alone'}"] = (
                pct(ms, 0.5),
                pct(ms, 0.99),
            )
        if busy_too:
            stop.set()
            thread.join()
    engine.dispose()
    with engine.connect() as conn:  # every answer stored, the participant advanced
        assert conn.execute(sa.select(db.participants.c.next_index)).scalar() == index
    return out


def run(
    server: str,
    load: str,
    trials: int,
    stimuli: Path,
    work: Path,
    workers: int | None = None,
    logs: Path | None = None,
):
    workers = workers or len(os.sched_getaffinity(0))  # `emostudy serve`'s default (Linux)
    think, ramp = {
        "saturating": ((0.0, 0.0), 0.0),
        "paced burst": ((0.5, 1.5), 0.0),
        "paced ramp": ((0.5, 1.5), 5.0),
    }[load]
    instance = work / f"{server}-{load}-{workers}".replace(" ", "-")
    log = (logs or work) / f"{instance.name}.access"
    env = {
        "EMOSTUDY_PROTOCOL": str(PROTOCOL),
        "EMOSTUDY_STIMULI": str(stimuli),
        "EMOSTUDY_INSTANCE": str(instance),
    }
    if server == "waitress":
        command = [
            sys.executable,
            "-m",
            "waitress",
            "--host=127.0.0.1",
            "--port={port}",
            "--threads=4",
            "study_app.wsgi:app",
        ]
    else:  # study_app.server.serve's settings, with a log
        command = [
            sys.executable,
            "-m",
            "gunicorn",
            "-k",
            "gthread",
            "-w",
            str(workers),
            "--threads",
            "16",
            "--keep-alive",
            "30",
            "--reuse-port",
            "-b",
            "127.0.0.1:{port}",
            "--access-logfile",
            str(log),
            "--access-logformat",
            "%(m)s %(U)s %(D)s %(p)s",
            "study_app.wsgi:app",
        ]
    with (
        ServerProcess([], instance=instance, env=env, command=command) as srv,
        FsyncProbe(work) as probe,
    ):
        t0 = time.perf_counter()
        results = run_bots(
            srv.url, N_BOTS, seed=1, think_s=think, stop_after=trials, patience=120.0, ramp_s=ramp
        )
        elapsed = time.perf_counter() - t0
    errors = [r.error for r in results if r.error]
    lat = [x for r in results for x in r.submit_ms]
    posts = (
        [
            f
            for f in (line.split() for line in log.read_text().splitlines())
            if f[:2] == ["POST", "/trial"]
        ]
        if log.exists()
        else []
    )
    inside = [int(f[2]) / 1000 for f in posts]
    per_worker = Counter(f[3] for f in posts)
    return {
        "server": server + (f" x{workers}" if server == "gunicorn" else ""),
        "load": load,
        "submits": len(lat),
        "per_s": len(lat) / elapsed,
        "p50": pct(lat, 0.5),
        "p99": pct(lat, 0.99),
        "server_p99": pct(inside, 0.99) if inside else None,
        "errors": len(errors),
        "fsync_p99": pct(probe.ms, 0.99) if probe.ms else None,
        "busiest": max(per_worker.values()) / len(posts) if posts else None,
    }


def main() -> None:
    trials = int(sys.argv[1]) if len(sys.argv) > 1 else 30
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}; {N_BOTS} bots x {trials} trials each"
    )
    try:
        import waitress  # noqa: F401

        servers = ["gunicorn", "waitress"]
    except ImportError:
        servers = ["gunicorn"]
        print("(waitress is not installed: pip install waitress to compare)")
    # `emostudy serve` keeps no access log; the one kept here to measure goes to memory
    # (tmpfs) where there is one, off the disk whose fsyncs every answer waits for.
    shm = "/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) else None
    with tempfile.TemporaryDirectory() as tmp, tempfile.TemporaryDirectory(dir=shm) as logs:
        work = Path(tmp)
        stimuli = build_cards(load_protocol(PROTOCOL), work / "stimuli", size=64)
        rows = [
            run(s, load, trials, stimuli, work, logs=Path(logs))
            for s in servers
            for load in ("saturating", "paced burst", "paced ramp")
        ]
        rows.append(
            run("gunicorn", "paced ramp", trials, stimuli, work, workers=1, logs=Path(logs))
        )
        held = lock_held(stimuli, work)
        lookup = lookup_cost(work)
        busy = beside_a_busy_thread(work)
    print(
        f"{'server':12} {'load':12} {'submits':>8} {'per s':>7} {'p50 ms':>8} {'p99 ms':>8}"
        f" {'server p99':>10} {'errors':>6} {'fsync p99':>9} {'busiest':>7}"
    )
    for r in rows:
        inside = f"{r['server_p99']:10.1f}" if r["server_p99"] is not None else f"{'-':>10}"
        busiest = f"{100 * r['busiest']:.0f} %" if r["busiest"] is not None else "-"
        print(
            f"{r['server']:12} {r['load']:12} {r['submits']:8d} {r['per_s']:7.1f} "
            f"{r['p50']:8.1f} {r['p99']:8.1f} {inside} {r['errors']:6d} "
            f"{r['fsync_p99'] or float('nan'):9.2f} {busiest:>7}"
        )
    print(
        "write lock held (median, one participant at a time): "
        + ", ".join(f"{kind} {ms:.2f} ms" for kind, ms in sorted(held.items()))
    )
    print(
        f"participant lookup, CPU per call: db.FirstRow {lookup['FirstRow']:.1f} us, "
        f"through SQLAlchemy's execution {lookup['SQLAlchemy']:.1f} us "
        f"({lookup['SQLAlchemy'] / lookup['FirstRow']:.1f}x)"
    )
    print(
        "storing an answer (p50 / p99 ms): "
        + "; ".join(f"{name} {p50:.2f} / {p99:.2f}" for name, (p50, p99) in busy.items())
    )
    by = {(r["server"].split()[0], r["load"]): r for r in rows[:-1]}
    if ("waitress", "saturating") in by:
        g, w = by[("gunicorn", "saturating")], by[("waitress", "saturating")]
        print(f"throughput gunicorn / waitress at saturation: {g['per_s'] / w['per_s']:.2f}x")
    paced = by[("gunicorn", "paced ramp")]
    print(
        f"target p99 <= 20 ms at {N_BOTS} concurrent (paced, ramp): {paced['p99']:.1f} ms "
        f"-> {'met' if paced['p99'] <= 20 else 'NOT met'}"
    )


if __name__ == "__main__":
    main()
