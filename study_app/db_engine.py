"""The study database's engine and connections: SQLite's pragmas, its writers taking turns
(a thread lock in a process, an ``flock`` across worker processes), reads on connections
of their own, and the two driver-level paths of the hot requests (:class:`FirstRow`,
:class:`OneStatement`). PostgreSQL gets a plain pooled engine. ``study_app.db`` re-exports
what the app uses."""

from __future__ import annotations

import contextlib
import fcntl
import os
import threading
import weakref
from collections import namedtuple
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import sqlalchemy as sa
from sqlalchemy.engine import Connection, Engine

__all__ = [
    "default_url",
    "make_engine",
    "after_fork",
    "sqlite_lock",
    "writing",
    "reading",
    "FirstRow",
    "OneStatement",
]


def default_url(instance_path: str | Path) -> str:
    return f"sqlite:///{Path(instance_path) / 'emostudy.sqlite'}"


def make_engine(url: str) -> Engine:
    """An engine for ``url``; SQLite gets WAL, full fsync and one serialised connection for
    writes (reads get connections of their own, see :func:`reading`)."""
    if not url.startswith("sqlite"):
        return sa.create_engine(url, pool_size=10, max_overflow=20, pool_pre_ping=True)
    # One connection per process for writes, used by one thread at a time (see
    # `sqlite_lock`): SQLite writes one transaction at a time anyway, and connections of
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
def sqlite_lock(engine: Engine, write: bool = False) -> Iterator[None]:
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
    with sqlite_lock(engine, write=True), engine.begin() as conn:
        yield conn


@contextlib.contextmanager
def reading(engine: Engine) -> Iterator[Connection]:
    """A connection for reads only: ``with reading(engine) as conn: ...`` (with SQLite, this
    thread's own read connection, which cannot write)."""
    reader = _locks(engine).reader if engine.dialect.name == "sqlite" else None
    if reader is None:
        with sqlite_lock(engine), engine.connect() as conn:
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
        with sqlite_lock(engine, write=True):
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


def _dbapi(pooled: Any) -> Any:
    # The DB-API connection under SQLAlchemy's pool wrapper; there while checked out.
    conn = pooled.driver_connection
    if conn is None:
        raise RuntimeError("the pooled database connection is closed")
    return conn
