"""The study database: tables, engine and transactions (SQLAlchemy Core).

SQLite (WAL, default) or PostgreSQL (``EMOSTUDY_DATABASE_URL``). Every write is one
transaction committed before the app answers, so an acknowledged response is on disk.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import threading
import weakref
from collections import namedtuple
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import sqlalchemy as sa
from sqlalchemy.engine import Connection, Engine

from emostudy.errors import InputError

__all__ = [
    "metadata",
    "users",
    "login_failures",
    "participants",
    "responses",
    "audit",
    "create_tables",
    "make_engine",
    "study",
    "init_db",
    "default_url",
    "reading",
    "FirstRow",
    "lock_for_assignment",
    "study_info",
    "DatabaseMismatch",
    "now_iso",
    "writing",
    "after_fork",
    "OneStatement",
]

metadata = sa.MetaData()


def now_iso(t: datetime | None = None) -> str:
    """UTC, fixed width, so that stored times also sort as text."""
    return (t or datetime.now(UTC)).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def inserted_id(result: sa.CursorResult) -> int:
    """The primary key of the row an INSERT wrote."""
    key = result.inserted_primary_key
    if key is None:
        raise RuntimeError("the INSERT returned no primary key")
    return int(key[0])


def _dbapi(pooled: Any) -> Any:
    # The DB-API connection under SQLAlchemy's pool wrapper; there while checked out.
    conn = pooled.driver_connection
    if conn is None:
        raise RuntimeError("the pooled database connection is closed")
    return conn


users = sa.Table(
    "users",
    metadata,
    sa.Column("id", sa.Integer, primary_key=True),
    sa.Column("name", sa.String(64), nullable=False, unique=True),
    sa.Column("password_hash", sa.String(256), nullable=False),
    sa.Column("created_at", sa.String(32), nullable=False),
    # A login cookie carries the version it was made under; logout and a password reset
    # raise it, which ends every session of the account (a saved cookie stops working).
    sa.Column("session_version", sa.Integer, nullable=False, server_default="0"),
)

# Failed logins per key ("user:NAME", "addr:IP") and until when the key is refused.
login_failures = sa.Table(
    "login_failures",
    metadata,
    sa.Column("key", sa.String(128), primary_key=True),
    sa.Column("failures", sa.Integer, nullable=False),
    sa.Column("first_at", sa.Float, nullable=False),
    sa.Column("locked_until", sa.Float, nullable=False),
)


class State:
    """A participant's states (plain strings, as stored): consent makes one ``ACTIVE``;
    from there ``COMPLETED``, ``SCREENED_OUT`` (the device check or the catch trials) or
    ``WITHDRAWN`` (by the experimenter). ``DECLINED`` never consented."""

    ACTIVE = "active"
    COMPLETED = "completed"
    DECLINED = "declined"
    SCREENED_OUT = "screened_out"
    WITHDRAWN = "withdrawn"


participants = sa.Table(
    "participants",
    metadata,
    sa.Column("id", sa.Integer, primary_key=True),
    sa.Column("code", sa.String(32), nullable=False, unique=True),  # participant_id in CSV
    sa.Column("token", sa.String(64), nullable=False, unique=True),  # secret, in the cookie
    sa.Column("state", sa.String(16), nullable=False),  # a State
    sa.Column("condition", sa.String(32)),
    sa.Column("language", sa.String(8), nullable=False),
    sa.Column("seed", sa.BigInteger),
    # JSON list of the trials' order keys (Trial.order_key), practice first
    sa.Column("trial_order", sa.Text),
    sa.Column("n_trials", sa.Integer, nullable=False, default=0),
    sa.Column("next_index", sa.Integer, nullable=False, default=0),
    sa.Column("presented_at", sa.String(32)),  # when trial next_index was last served
    sa.Column("consent_version", sa.String(64)),
    sa.Column("consent_at", sa.String(32)),
    sa.Column("created_at", sa.String(32), nullable=False),
    sa.Column("last_seen_at", sa.String(32), nullable=False),
    sa.Column("completed_at", sa.String(32)),
    sa.Column("completion_code", sa.String(32)),
    # Recruitment platform ids from the entry URL (JSON {name: value}) and the participant's
    # id there, by which a returning participant resumes; never used to authenticate.
    sa.Column("platform_ids", sa.Text),
    sa.Column("platform_pid", sa.String(64), index=True),
    # The device check's measurements (JSON) and why the app screened the participant out.
    sa.Column("device", sa.Text),
    sa.Column("screen_out_reason", sa.String(200)),
    sa.Index("ix_participants_state_condition", "state", "condition"),
)

responses = sa.Table(
    "responses",
    metadata,
    sa.Column("id", sa.Integer, primary_key=True),
    sa.Column("participant_id", sa.Integer, sa.ForeignKey("participants.id"), nullable=False),
    sa.Column("trial_index", sa.Integer, nullable=False),
    sa.Column("stimulus_id", sa.String(128), nullable=False),
    sa.Column("practice", sa.Boolean, nullable=False),
    # The stimulus' levels, copied from the protocol when stored, so an export needs no lookup.
    sa.Column("role", sa.String(16), nullable=False),
    sa.Column("character", sa.String(64), nullable=False),
    sa.Column("method", sa.String(32), nullable=False),
    sa.Column("emotion", sa.String(32), nullable=False),
    sa.Column("actor", sa.String(8), nullable=False),
    sa.Column("kind", sa.String(8), nullable=False),
    sa.Column("response_expression", sa.String(32), nullable=False),
    sa.Column("intensity", sa.Integer, nullable=False),
    sa.Column("appeal", sa.Integer, nullable=False),
    sa.Column("rt_ms", sa.Float, nullable=False),
    sa.Column("presented_at", sa.String(32), nullable=False),
    sa.Column("answered_at", sa.String(32), nullable=False),
    sa.Column("video_started_ms", sa.Float),
    sa.Column("playback_events", sa.Text),
    sa.Column("playback_error", sa.Boolean, nullable=False, default=False),
    sa.Column("catch_id", sa.String(64)),  # an attention check's id, else NULL
    # A double submit (double click, resend after a time-out) hits this and stores once.
    sa.UniqueConstraint("participant_id", "trial_index", name="uq_response_trial"),
)

# One row per key: the protocol this database belongs to (id, version, condition factor).
study = sa.Table(
    "study",
    metadata,
    sa.Column("key", sa.String(64), primary_key=True),
    sa.Column("value", sa.Text, nullable=False),
)

audit = sa.Table(
    "audit",
    metadata,
    sa.Column("id", sa.Integer, primary_key=True),
    sa.Column("at", sa.String(32), nullable=False),
    sa.Column("actor", sa.String(64), nullable=False),
    sa.Column("action", sa.String(32), nullable=False),
    sa.Column("detail", sa.Text, nullable=False),
)


def default_url(instance_path: str | Path) -> str:
    return f"sqlite:///{Path(instance_path) / 'emostudy.sqlite'}"


def make_engine(url: str) -> Engine:
    """An engine for ``url``; SQLite gets WAL, full fsync and one serialised connection for
    writes (reads get connections of their own, see :func:`reading`)."""
    if not url.startswith("sqlite"):
        return sa.create_engine(url, pool_size=10, max_overflow=20, pool_pre_ping=True)
    # One connection per process for writes, used by one thread at a time (see
    # `_sqlite_lock`): SQLite writes one transaction at a time anyway, and connections of
    # one process that wait on each other inside SQLite (its busy handler sleeps) cost 100x
    # the work under load.
    return _sqlite_engine(url, sa.pool.StaticPool, readonly=False)


def _sqlite_engine(url, poolclass, readonly: bool, **pool) -> Engine:
    engine = sa.create_engine(
        url, poolclass=poolclass, **pool, connect_args={"timeout": 30, "check_same_thread": False}
    )

    @sa.event.listens_for(engine, "connect")
    def _pragmas(dbapi_conn, _record) -> None:
        dbapi_conn.isolation_level = None  # we issue BEGIN ourselves, below
        cur = dbapi_conn.cursor()
        cur.execute("PRAGMA journal_mode=WAL")
        cur.execute("PRAGMA synchronous=FULL")  # a commit survives power loss, not just a crash
        cur.execute("PRAGMA foreign_keys=ON")
        cur.execute("PRAGMA busy_timeout=30000")  # other processes (several workers)
        if readonly:
            cur.execute("PRAGMA query_only=ON")
        cur.close()

    @sa.event.listens_for(engine, "begin")
    def _begin(conn: Connection) -> None:
        # IMMEDIATE takes the write lock at the start, so that read-then-write transactions
        # (assignment, submit) of different processes cannot interleave.
        only_reads = readonly or conn.get_execution_options().get("emostudy_readonly")
        # On the driver's connection: sent through SQLAlchemy's execution, this one
        # statement was a fifth to a quarter of a read's CPU (docs/benchmarks.md).
        _dbapi(conn.connection).execute("BEGIN" if only_reads else "BEGIN IMMEDIATE")

    return engine


class _SqliteLocks:
    """What serialises one SQLite database's writers, and its readers' connections.

    In a process, one thread at a time uses the one write connection (a
    ``threading.Lock``). Across processes (``serve --workers N``), a write transaction also
    holds an exclusive ``flock`` on ``<database>.lock``: a writer waiting there wakes the
    moment the lock is free, where waiting inside SQLite means its busy handler's sleeps
    (1, 2, 5, 10 … ms). The kernel drops the lock when a process dies (kill -9 included).

    Reads take neither: in WAL mode they do not block writers, nor writers them, so each
    thread reads on a connection of its own. Before that, a read queued behind every write
    of the process for the one connection: under 100 participants a stimulus GET, which
    only reads, took 63-134 ms (p99) inside the server, and 13-17 ms after."""

    def __init__(self, engine: Engine):
        database = engine.url.database
        self.thread = threading.Lock()
        memory = database in (None, "", ":memory:")
        self.path = None if memory else f"{database}.lock"
        # An in-memory database exists only on its one connection: reads share it.
        self.reader = (
            None
            if memory
            else _sqlite_engine(
                engine.url, sa.pool.SingletonThreadPool, readonly=True, pool_size=64
            )
        )
        self._fd: tuple[int, int] | None = None  # (pid, fd): the file is opened per process

    def fd(self) -> int | None:
        if self.path is None:
            return None
        # Not across a fork: a shared open file would share the lock, excluding no one.
        if self._fd is None or self._fd[0] != os.getpid():
            self._fd = (os.getpid(), os.open(self.path, os.O_RDWR | os.O_CREAT, 0o600))
        return self._fd[1]


_SQLITE_LOCKS: weakref.WeakKeyDictionary[Engine, _SqliteLocks] = weakref.WeakKeyDictionary()
_MAKING = threading.Lock()


def _locks(engine: Engine) -> _SqliteLocks:
    locks = _SQLITE_LOCKS.get(engine)
    if locks is None:
        with _MAKING:
            locks = _SQLITE_LOCKS.get(engine)
            if locks is None:
                locks = _SQLITE_LOCKS[engine] = _SqliteLocks(engine)
    return locks


def after_fork(engine: Engine) -> None:
    """In a forked worker: drop the parent's connections (a child must not use them)."""
    engine.dispose(close=False)
    locks = _SQLITE_LOCKS.get(engine) if engine.dialect.name == "sqlite" else None
    if locks is not None and locks.reader is not None:
        locks.reader.dispose(close=False)


@contextlib.contextmanager
def _sqlite_lock(engine: Engine, write: bool = False) -> Iterator[None]:
    if engine.dialect.name != "sqlite":
        yield
        return
    locks = _locks(engine)
    with locks.thread:
        fd = locks.fd() if write else None
        if fd is None:
            yield
            return
        fcntl.flock(fd, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)


@contextlib.contextmanager
def writing(engine: Engine) -> Iterator[Connection]:
    """One write transaction, committed on exit: ``with writing(engine) as conn: ...``."""
    with _sqlite_lock(engine, write=True), engine.begin() as conn:
        yield conn


@contextlib.contextmanager
def reading(engine: Engine) -> Iterator[Connection]:
    """A connection for reads only: ``with reading(engine) as conn: ...`` (with SQLite, this
    thread's own read connection, which cannot write)."""
    reader = _locks(engine).reader if engine.dialect.name == "sqlite" else None
    if reader is None:
        with _sqlite_lock(engine), engine.connect() as conn:
            yield conn.execution_options(emostudy_readonly=True)
        return
    with reader.connect() as conn:
        yield conn


class FirstRow:
    """A SELECT of plain columns (integers and text, no type conversion) for its first row,
    or None: ``by_token = FirstRow(stmt); row = by_token(engine, token=...)``.

    With SQLite it runs on this thread's read connection's driver, in one statement's
    implicit transaction. Every participant request looks its participant up, and through
    :func:`reading` and SQLAlchemy's execution that took 0.12-0.17 ms of CPU, against
    0.01-0.03 ms so (docs/benchmarks.md). The row has the statement's column names as
    attributes, as SQLAlchemy's rows do."""

    def __init__(self, stmt: sa.Select):
        self.stmt = stmt
        self._row: Any = namedtuple("Row", stmt.selected_columns.keys())  # type: ignore[misc]
        self._sqlite: _DriverSQL | None = None

    def __call__(self, engine: Engine, **params):
        reader = _locks(engine).reader if engine.dialect.name == "sqlite" else None
        if reader is None:
            with reading(engine) as conn:
                return conn.execute(self.stmt, params).first()
        self._sqlite = self._sqlite or _driver_sql(self.stmt, engine)
        fairy = reader.raw_connection()  # this thread's own (SingletonThreadPool)
        try:
            got = _dbapi(fairy).execute(*self._sqlite.args(params)).fetchone()
        finally:
            fairy.close()
        return None if got is None else self._row(*got)


class OneStatement:
    """A write that is one statement, committed alone, on SQLite's write connection's
    driver: ``advance = OneStatement(stmt); n = advance(engine, **params)`` gives the number
    of rows it wrote, or None where the engine is not SQLite (write by :func:`writing`).

    Why: while a thread holds the write lock, it gives up the interpreter at every call into
    SQLite (BEGIN, each statement, COMMIT) and, when another request is running Python, gets
    it back only after the switch interval (5 ms). Every answer of every worker queues
    behind those waits. Beside a busy thread a transaction of five statements took 42-64 ms
    (p50) in most runs, one statement 5.5-6 ms; alone 0.5-0.9 and 0.2-0.4 ms
    (docs/benchmarks.md)."""

    def __init__(self, stmt: sa.Insert | sa.Update | sa.Delete):
        self.stmt = stmt
        self._sqlite: _DriverSQL | None = None

    def __call__(self, engine: Engine, **params) -> int | None:
        if engine.dialect.name != "sqlite":
            return None
        self._sqlite = self._sqlite or _driver_sql(self.stmt, engine)
        with _sqlite_lock(engine, write=True):
            fairy = engine.raw_connection()  # the process's one write connection
            try:
                return _dbapi(fairy).execute(*self._sqlite.args(params)).rowcount
            finally:
                fairy.close()


class _DriverSQL(namedtuple("_DriverSQL", "sql keys defaults")):
    """A statement compiled for the sqlite3 driver: its SQL, its parameters' order, and the
    values the statement itself gives (its literals)."""

    def args(self, params: dict) -> tuple[str, list]:
        given = {**self.defaults, **params}
        return self.sql, [given[k] for k in self.keys]  # a KeyError names a missing one


def _driver_sql(stmt: sa.ClauseElement, engine: Engine) -> _DriverSQL:
    compiled: Any = stmt.compile(dialect=engine.dialect)  # an SQLCompiler: positiontup
    literals = {k: v for k, v in compiled.params.items() if v is not None}
    return _DriverSQL(str(compiled), tuple(compiled.positiontup), literals)


# SQLite: storing an answer advances its participant to the next trial in the same
# statement, so that an answer can be one statement under the write lock (`OneStatement`).
# The app's transactions set the same values themselves (PostgreSQL has no trigger).
_ADVANCE_ON_ANSWER = """CREATE TRIGGER IF NOT EXISTS answer_advances_participant
AFTER INSERT ON responses BEGIN
  UPDATE participants SET next_index = NEW.trial_index + 1, last_seen_at = NEW.answered_at,
                          presented_at = NEW.answered_at
  WHERE id = NEW.participant_id;
END"""


def create_tables(engine: Engine) -> None:
    """Create what is missing, including the columns later versions added to old tables."""
    metadata.create_all(engine)
    if engine.dialect.name == "sqlite":
        with engine.begin() as conn:
            conn.exec_driver_sql(_ADVANCE_ON_ANSWER)
    added = {
        "users": {"session_version": "INTEGER NOT NULL DEFAULT 0"},
        "participants": {
            "platform_ids": "TEXT",
            "platform_pid": "VARCHAR(64)",
            "device": "TEXT",
            "screen_out_reason": "VARCHAR(200)",
        },
        "responses": {"catch_id": "VARCHAR(64)"},
    }
    inspector = sa.inspect(engine)
    for table, columns in added.items():
        have = {c["name"] for c in inspector.get_columns(table)}
        for name, kind in columns.items():
            if name not in have:
                with engine.begin() as conn:
                    conn.execute(sa.text(f"ALTER TABLE {table} ADD COLUMN {name} {kind}"))


@contextlib.contextmanager
def _schema_lock(engine: Engine) -> Iterator[None]:
    """Workers starting at once on a fresh database make its tables in turn: each checks
    for a table and then creates it, and two doing that together collide ("table already
    exists", "database is locked"), so one worker failed to boot."""
    if engine.dialect.name == "postgresql":
        with engine.connect() as conn:
            conn.execute(sa.text("SELECT pg_advisory_lock(4243)"))  # held by this session
            try:
                yield
            finally:
                conn.execute(sa.text("SELECT pg_advisory_unlock(4243)"))
        return
    with _sqlite_lock(engine, write=True):
        yield


def init_db(engine: Engine, protocol) -> None:
    """Create the tables; a database belongs to one protocol id and version."""
    with _schema_lock(engine):
        _init_db(engine, protocol)


def _init_db(engine: Engine, protocol) -> None:
    create_tables(engine)
    want = {
        "protocol_id": protocol.id,
        "protocol_version": protocol.version,
        "condition_factor": protocol.stimulus_kind_by,
    }
    with engine.begin() as conn:
        have = dict(conn.execute(sa.select(study.c.key, study.c.value)).all())
        if not have:
            conn.execute(study.insert(), [{"key": k, "value": v} for k, v in want.items()])
        elif have != want:
            raise DatabaseMismatch(
                f"{engine.url.render_as_string(hide_password=True)}: this database holds "
                f"protocol {have.get('protocol_id')} {have.get('protocol_version')}, not "
                f"{protocol.id} {protocol.version}; use another database (--database) or "
                "instance folder for another protocol or version"
            )


def study_info(conn: Connection) -> dict[str, str]:
    return dict(conn.execute(sa.select(study.c.key, study.c.value)).all())


class DatabaseMismatch(InputError):
    """The database was made for another protocol or version."""


def lock_for_assignment(conn: Connection) -> None:
    """Serialise balanced assignment across workers (SQLite: BEGIN IMMEDIATE already does)."""
    if conn.dialect.name == "postgresql":
        conn.execute(sa.text("SELECT pg_advisory_xact_lock(4242)"))
