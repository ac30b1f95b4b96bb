"""The real server (waitress, a child process on 127.0.0.1) with HTTP bots: a dry run, the
load test and the kill -9 fault test. Every loop here is bounded in count and time."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import pytest
import sqlalchemy as sa
from flask import Flask

from emostudy.rawcsv import read_raw_csv
from study_app import db
from study_app.bots import Bot, RandomPolicy, bot_seed, run_bots
from study_app.server import ServerProcess

ROOT = Path(__file__).resolve().parents[2]
PROTOCOL = str(ROOT / "protocols" / "mm23.yaml")


def _serve(cards, instance: Path, port: int | None = None, **kw) -> ServerProcess:
    return ServerProcess(
        ["--protocol", PROTOCOL, "--stimuli", str(cards), "--seed", "5"],
        instance=instance,
        port=port,
        log=instance.parent / "server.log",
        **kw,
    )


def _emostudy(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "emostudy", *args], capture_output=True, text=True, timeout=120
    )


def _engine(instance: Path):
    return db.make_engine(db.default_url(instance))


@pytest.mark.slow
def test_bots_take_the_study_and_the_cli_exports_it(tmp_path, cards, mm23):
    instance = tmp_path / "instance"
    policy = tmp_path / "always_happy.py"
    policy.write_text(
        "def answer(view, stimulus, rng):\n"
        "    # It gets the served bytes: a PNG or an MP4.\n"
        "    assert stimulus[:4] == b'\\x89PNG' or stimulus[4:8] == b'ftyp'\n"
        "    return {'response_expression': 'happiness', 'intensity': 7, 'appeal': 6,\n"
        "            'rt_ms': 900}\n"
    )
    with _serve(cards, instance) as srv:
        results = run_bots(srv.url, 6, seed=3)
        proc = _emostudy(
            "bots", "--url", srv.url, "--n", "2", "--seed", "4", "--policy", str(policy)
        )
        assert proc.returncode == 0, proc.stderr
        assert "2 of 2 bots completed; 184 answers acknowledged" in proc.stdout
    assert all(r.error is None and r.completion_code for r in results)
    out = tmp_path / "raw.csv"
    proc = _emostudy(
        "export", "--database", db.default_url(instance), "--out", str(out), "--protocol", PROTOCOL
    )
    assert proc.returncode == 0, proc.stderr
    raw = read_raw_csv(out, mm23)
    assert len(raw) == 8 * 92 and raw["participant_id"].nunique() == 8
    assert Counter(raw.groupby("participant_id")["media"].first()) == {"video": 4, "image": 4}
    happy = raw.groupby("participant_id")["response_expression"].agg(set)
    assert sum(v == {"happiness"} for v in happy) == 2  # the two policy-file bots
    proc = _emostudy("analyze", str(out), "--protocol", PROTOCOL, "--out", str(tmp_path / "r"))
    assert proc.returncode == 0, proc.stderr
    with _engine(instance).connect() as conn:
        codes = set(conn.execute(sa.select(db.participants.c.completion_code)).scalars())
    assert {r.completion_code for r in results} <= codes


@pytest.mark.slow
def test_cli_add_user_and_database_errors(tmp_path):
    instance = tmp_path / "instance"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "emostudy",
            "admin",
            "add-user",
            "ada",
            "--password-stdin",
            "--instance",
            str(instance),
        ],
        input="correct horse battery\n",
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    with _engine(instance).connect() as conn:
        (name, pw) = conn.execute(sa.select(db.users.c.name, db.users.c.password_hash)).one()
    assert name == "ada" and "correct horse" not in pw
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "emostudy",
            "admin",
            "add-user",
            "bob",
            "--password-stdin",
            "--instance",
            str(instance),
        ],
        input="short\n",
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "at least 10 characters" in proc.stderr
    proc = _emostudy("export", "--database", "nosuchdialect://x", "--out", str(tmp_path / "x.csv"))
    assert proc.returncode != 0 and not (tmp_path / "x.csv").exists()


def _listening(port: int) -> int:
    """How many sockets listen on 127.0.0.1:``port`` (the kernel's table, any process)."""
    rows = Path("/proc/net/tcp").read_text().splitlines()[1:]
    return sum(1 for r in rows if r.split()[1] == f"0100007F:{port:04X}" and r.split()[3] == "0A")


def test_each_worker_listens_and_a_second_server_on_the_port_is_refused(tmp_path, cards):
    """``serve`` gives each worker a socket of its own (the kernel spreads connections over
    them); a second ``serve`` on that port would share it silently, so it must fail, clearly
    and before it writes anything, and the first keeps serving."""
    first = tmp_path / "first"
    with ServerProcess(
        ["--protocol", PROTOCOL, "--stimuli", str(cards), "--workers", "2"],
        instance=first,
        log=tmp_path / "server.log",
    ) as srv:
        deadline = time.monotonic() + 20  # /healthz answered once one worker is up
        while _listening(srv.port) < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert _listening(srv.port) == 2
        second = _emostudy(
            "serve",
            "--protocol",
            PROTOCOL,
            "--stimuli",
            str(cards),
            "--instance",
            str(tmp_path / "second"),
            "--host",
            "127.0.0.1",
            "--port",
            str(srv.port),
            "--workers",
            "2",
        )
        assert second.returncode != 0
        assert f"127.0.0.1:{srv.port} is in use" in second.stderr
        assert not (tmp_path / "second" / "emostudy.sqlite").exists()
        assert [r.error for r in run_bots(srv.url, 2, seed=3, stop_after=2)] == [None, None]
    with socket.socket() as s:  # and a plain listener on a port: the same
        s.bind(("127.0.0.1", 0))
        s.listen()
        other = _emostudy(
            "serve",
            "--protocol",
            PROTOCOL,
            "--stimuli",
            str(cards),
            "--instance",
            str(tmp_path / "third"),
            "--host",
            "127.0.0.1",
            "--port",
            str(s.getsockname()[1]),
        )
    assert other.returncode != 0 and "is in use" in other.stderr


@pytest.mark.slow
def test_load_100_concurrent_participants(tmp_path, cards):
    """100 bots × 92 trials (91 + practice) at once against waitress: all stored, once."""
    instance = tmp_path / "instance"
    t0 = time.monotonic()
    with _serve(cards, instance) as srv:
        results = run_bots(srv.url, 100, seed=9, patience=120.0)
    elapsed = time.monotonic() - t0
    assert elapsed < 600
    assert [r.error for r in results if r.error] == []
    with _engine(instance).connect() as conn:
        n = conn.execute(sa.select(sa.func.count()).select_from(db.responses)).scalar()
        measured = conn.execute(
            sa.select(sa.func.count())
            .select_from(db.responses)
            .where(db.responses.c.practice.is_(False))
        ).scalar()
        dupes = conn.execute(
            sa.select(db.responses.c.participant_id, db.responses.c.trial_index, sa.func.count())
            .group_by(db.responses.c.participant_id, db.responses.c.trial_index)
            .having(sa.func.count() > 1)
        ).all()
        media = Counter(conn.execute(sa.select(db.participants.c.condition)).scalars())
    assert measured == 9100 and n == 9200 and dupes == []
    assert media == {"video": 50, "image": 50}
    lat = sorted(x for r in results for x in r.submit_ms)
    print(
        f"\nload: 100 bots, {n} responses in {elapsed:.1f} s; submit p50 "
        f"{lat[len(lat) // 2]:.1f} ms, p99 {lat[int(len(lat) * 0.99)]:.1f} ms"
    )


def _token_of(bot: Bot, instance: Path) -> str:
    """The participant token inside a bot's (signed) session cookie."""
    app = Flask("decode")
    app.secret_key = (instance / "secret_key").read_text().strip()
    serializer = app.session_interface.get_signing_serializer(app)
    return serializer.loads(bot.client.cookies["session"])["ptoken"]


@pytest.mark.slow
def test_kill_9_loses_no_acknowledged_answer_and_sessions_resume(tmp_path, cards):
    instance = tmp_path / "instance"
    srv = _serve(cards, instance).start()
    bots = [
        Bot(srv.url, RandomPolicy(), bot_seed(21, i), i, think_s=(0.0, 0.01), patience=90.0)
        for i in range(12)
    ]
    results: dict[int, object] = {}
    threads = [
        threading.Thread(target=lambda b=b: results.__setitem__(b.number, b.run())) for b in bots
    ]
    try:
        for t in threads:
            t.start()
        deadline = time.monotonic() + 120
        while sum(len(b.client.cookies) > 0 for b in bots) < 12 or _count(instance) < 300:
            assert time.monotonic() < deadline, "bots did not get going"
            time.sleep(0.05)
        srv.kill()
        # What the bots hold as acknowledged now must already be on disk.
        acked = {b.number: list(b.result.acknowledged) for b in bots}
        stored = _stored(instance)
        for b in bots:
            have = stored.get(_token_of(b, instance), set())
            assert set(acked[b.number]) <= have, f"bot {b.number} lost an acknowledged answer"
        time.sleep(1.0)
        srv = _serve(cards, instance, port=srv.port).start()
        for t in threads:
            t.join(timeout=180)
        assert not any(t.is_alive() for t in threads)
    finally:
        srv.stop()
    assert all(r.error is None and r.completion_code for r in results.values()), [
        r.error for r in results.values()
    ]
    assert any(r.retries for r in results.values())
    stored = _stored(instance)
    assert sorted(len(v) for v in stored.values()) == [92] * 12


def _count(instance: Path) -> int:
    with _engine(instance).connect() as conn:
        return conn.execute(sa.select(sa.func.count()).select_from(db.responses)).scalar()


def _stored(instance: Path) -> dict[str, set[int]]:
    engine = _engine(instance)
    with engine.connect() as conn:
        rows = conn.execute(
            sa.select(db.participants.c.token, db.responses.c.trial_index).join(db.responses)
        ).all()
    engine.dispose()
    out: dict[str, set[int]] = {}
    for token, index in rows:
        out.setdefault(token, set()).add(index)
    return out


@pytest.mark.slow
def test_demo_end_to_end_with_relative_paths(tmp_path):
    """`emostudy demo` from another folder: cards → server → bots → export → reports (the
    real stimulus build is tested in test_build.py; here the cards keep it fast)."""
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "emostudy",
            "demo",
            "--protocol",
            PROTOCOL,
            "--participants",
            "4",
            "--out",
            "out",
            "--stimuli",
            "cards",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    raw = read_raw_csv(tmp_path / "out" / "raw.csv")
    assert raw["participant_id"].nunique() == 4 and len(raw) == 4 * 92
    assert (tmp_path / "out" / "report" / "index.html").exists()
    assert (tmp_path / "out" / "simulated" / "report" / "index.html").exists()


@pytest.mark.slow
def test_several_workers_on_postgresql(tmp_path, cards, mm23, postgres_server):
    """gunicorn with 3 worker processes on one PostgreSQL database: 12 concurrent bots,
    balanced 6/6, every session complete, nothing stored twice."""
    from conftest import _fresh_pg_database

    url = _fresh_pg_database(postgres_server)
    instance = tmp_path / "instance"
    srv = ServerProcess(
        [
            "--protocol",
            PROTOCOL,
            "--stimuli",
            str(cards),
            "--database",
            url,
            "--workers",
            "3",
            "--threads",
            "4",
        ],
        instance=instance,
        log=tmp_path / "server.log",
    )
    with srv:
        results = run_bots(srv.url, 12, seed=8)
    assert [r.error for r in results if r.error] == []
    out = tmp_path / "raw.csv"
    proc = _emostudy("export", "--database", url, "--out", str(out), "--protocol", PROTOCOL)
    assert proc.returncode == 0, proc.stderr
    raw = read_raw_csv(out, mm23)  # rejects duplicated (participant, trial) rows
    assert len(raw) == 12 * 92
    assert Counter(raw.groupby("participant_id")["media"].first()) == {"video": 6, "image": 6}
