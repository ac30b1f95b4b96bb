"""Many requests at once: at most two run the app per process; with SQLite, reads never
queue behind a write, and the writers of different processes take turns on a lock file,
not in SQLite's busy handler."""

from __future__ import annotations

import fcntl
import io
import os
import subprocess
import sys
import threading
import time

import sqlalchemy as sa

from study_app import db, db_engine
from study_app.security import BodyDeadline, ExecutionSlots

HOLD = """
import sys, time
from study_app import db
engine = db.make_engine(sys.argv[1])
with db.writing(engine) as conn:
    conn.execute(db.study.insert().values(key="child", value="1"))
    print("held", flush=True)
    sys.stdin.readline()
print("released", flush=True)
"""


def _engine(tmp_path):
    engine = db.make_engine(f"sqlite:///{tmp_path / 'study.sqlite'}")
    db.create_tables(engine)
    return engine


def _keys(engine) -> list[str]:
    with db.reading(engine) as conn:
        return sorted(conn.execute(sa.select(db.study.c.key)).scalars())


def test_a_read_does_not_wait_for_an_open_write(tmp_path):
    """A write transaction is open (uncommitted) in one thread: another thread's read runs
    at once and sees the last committed state. Reads used to queue for the process's one
    connection behind every write."""
    engine = _engine(tmp_path)
    inside, finish = threading.Event(), threading.Event()

    def write() -> None:
        with db.writing(engine) as conn:
            conn.execute(db.study.insert().values(key="pending", value="1"))
            inside.set()
            finish.wait(10)

    writer = threading.Thread(target=write)
    writer.start()
    assert inside.wait(10)
    seen: list[list[str]] = []
    reader = threading.Thread(target=lambda: seen.append(_keys(engine)))
    reader.start()
    reader.join(5)
    done_while_open = not reader.is_alive()
    finish.set()
    writer.join(10)
    reader.join(10)
    assert done_while_open and seen == [[]]
    assert _keys(engine) == ["pending"]


def test_a_read_connection_cannot_write(tmp_path):
    engine = _engine(tmp_path)
    with db.reading(engine) as conn:
        try:
            conn.execute(db.study.insert().values(key="x", value="1"))
        except sa.exc.OperationalError as exc:
            assert "readonly" in str(exc).replace(" ", "").lower()
        else:
            raise AssertionError("a read connection wrote")


def test_a_first_row_read_gives_sqlalchemys_row_and_does_not_wait_for_a_write(tmp_path):
    """db.FirstRow, the participant lookup of every request, reads SQLite's driver
    directly: the same values and names as SQLAlchemy's row, None for no row, the last
    committed state while a write is open, and the same on an in-memory database."""
    by_token = db.FirstRow(
        sa.select(db.participants).where(db.participants.c.token == sa.bindparam("token"))
    )
    pt = db.participants
    rows = [
        dict(
            code=f"P{k}",
            token=f"t{k}",
            state="active",
            language="en",
            seed=2**40 + k,
            trial_order='["a", "b"]',
            created_at="2026-12-23T00:00:00Z",
            last_seen_at="2026-12-23T00:00:00Z",
        )
        for k in range(3)
    ]
    for engine in (_engine(tmp_path), db.make_engine("sqlite://")):
        db.create_tables(engine)
        with db.writing(engine) as conn:
            conn.execute(pt.insert(), rows)
        with db.reading(engine) as conn:
            want = conn.execute(sa.select(pt).where(pt.c.token == "t1")).first()
        got = by_token(engine, token="t1")
        assert tuple(got) == tuple(want) and got.seed == 2**40 + 1 and got.code == "P1"
        assert got.trial_order == '["a", "b"]' and got.next_index == 0
        assert by_token(engine, token="nobody") is None
        assert by_token(engine, token="t1' OR '1'='1") is None
    engine = db.make_engine(f"sqlite:///{tmp_path / 'other.sqlite'}")
    db.create_tables(engine)
    inside, finish = threading.Event(), threading.Event()

    def write() -> None:
        with db.writing(engine) as conn:
            conn.execute(pt.insert(), rows[:1])
            inside.set()
            finish.wait(10)

    writer = threading.Thread(target=write)
    writer.start()
    assert inside.wait(10)
    seen: list = []
    reader = threading.Thread(target=lambda: seen.append(by_token(engine, token="t0")))
    reader.start()
    reader.join(5)
    done_while_open = not reader.is_alive()
    finish.set()
    writer.join(10)
    assert done_while_open and seen == [None]
    assert by_token(engine, token="t0").code == "P0"


def test_writers_of_two_processes_take_turns_on_the_lock_file(tmp_path):
    engine = _engine(tmp_path)
    url = str(engine.url)
    child = subprocess.Popen(
        [sys.executable, "-c", HOLD, url],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        cwd=os.getcwd(),
    )
    try:
        assert child.stdout.readline().strip() == "held"
        lock_file = tmp_path / "study.sqlite.lock"
        with open(lock_file) as f:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                held_by_child = True
            else:
                held_by_child = False
        assert held_by_child
        child.stdin.write("\n")
        child.stdin.flush()
        assert child.stdout.readline().strip() == "released"
        with db.writing(engine) as conn:  # free again: this process's turn
            conn.execute(db.study.insert().values(key="parent", value="1"))
    finally:
        child.kill()
        child.wait(10)
    assert _keys(engine) == ["child", "parent"]


def test_a_forked_worker_opens_the_lock_file_anew(tmp_path):
    """gunicorn forks its workers from a process that made the engine: a lock file opened
    before the fork would be one open file in both, and the lock would exclude no one."""
    engine = _engine(tmp_path)
    with db.writing(engine):
        pass  # the parent has opened its lock file
    go_r, go_w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the worker
        code = 5
        try:
            db.after_fork(engine)
            os.read(go_r, 1)  # the parent now holds the write lock
            try:
                fcntl.flock(db_engine._locks(engine).fd(), fcntl.LOCK_EX | fcntl.LOCK_NB)
                code = 4  # got it while the parent held it
            except BlockingIOError:
                code = 3
        finally:
            os._exit(code)
    with db.writing(engine):
        os.write(go_w, b"x")
        _, status = os.waitpid(pid, 0)
    os.close(go_r)
    os.close(go_w)
    assert os.WEXITSTATUS(status) == 3


def test_at_most_two_requests_run_the_app_at_once():
    """Sixteen requests arrive together: two run the app at a time, the others wait for a
    slot, and all are answered. Two clients whose bodies have not arrived take no slot:
    everyone else is answered while they are still sending."""
    running, most, lock = [0], [0], threading.Lock()
    arrived = threading.Event()

    def app(environ, start_response):
        with lock:
            running[0] += 1
            most[0] = max(most[0], running[0])
        time.sleep(0.01)
        with lock:
            running[0] -= 1
        start_response("200 OK", [])
        return [environ["wsgi.input"].read()]

    class Slow:
        """A body that arrives only when the test says so."""

        def read(self, n=-1):
            arrived.wait(10)
            return b"x"

    wrapped = ExecutionSlots(app, slots=2)
    outer = BodyDeadline(wrapped)
    bodies: list[bytes] = []

    def call(environ) -> None:
        bodies.append(b"".join(outer(environ, lambda *a: None)))

    slow = [
        threading.Thread(target=call, args=({"CONTENT_LENGTH": "1", "wsgi.input": Slow()},))
        for _ in range(2)
    ]
    fast = [
        threading.Thread(target=call, args=({"wsgi.input": io.BytesIO(b"")},)) for _ in range(16)
    ]
    for t in slow + fast:
        t.start()
    for t in fast:
        t.join(10)
    answered_while_sending = sum(not t.is_alive() for t in fast)
    arrived.set()
    for t in slow:
        t.join(10)
    assert answered_while_sending == 16 and most[0] == 2
    assert len(bodies) == 18 and bodies.count(b"x") == 2


def test_workers_starting_at_once_make_the_tables_in_turn(db_url, mm23, monkeypatch):
    """Four workers start on a fresh database together (gunicorn -w 4 study_app.wsgi:app):
    each checks for each table and creates it, with a pause between the two here so that
    they would overlap. None fails, and the database is made once."""
    dialect = type(db.make_engine(db_url).dialect)
    has_table = dialect.has_table

    def slow_has_table(self, *args, **kwargs):
        found = has_table(self, *args, **kwargs)
        time.sleep(0.02)  # another worker runs meanwhile
        return found

    monkeypatch.setattr(dialect, "has_table", slow_has_table)
    errors: list[Exception] = []
    engines = [db.make_engine(db_url) for _ in range(4)]

    def start(engine) -> None:
        try:
            db.init_db(engine, mm23)
        except Exception as exc:  # the failure is the finding
            errors.append(exc)

    threads = [threading.Thread(target=start, args=(e,)) for e in engines]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert errors == []
    with engines[0].connect() as conn:
        assert db.study_info(conn)["protocol_id"] == mm23.id
        assert conn.execute(sa.select(sa.func.count()).select_from(db.study)).scalar() == 3
    for e in engines:
        e.dispose()
