"""The study database: tables, engine and transactions (SQLAlchemy Core).

SQLite (WAL, default) or PostgreSQL (``EMOSTUDY_DATABASE_URL``). Every write is one
transaction committed before the app answers, so an acknowledged response is on disk.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from datetime import UTC, datetime

import sqlalchemy as sa
from sqlalchemy.engine import Connection, Engine

from emostudy.errors import InputError
from study_app.db_engine import (  # the engine and connections, used as db.<name>
    FirstRow,
    OneStatement,
    after_fork,
    default_url,
    make_engine,
    reading,
    sqlite_lock,
    writing,
)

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
    # id there: one row per id (each person once), never a key to a session.
    sa.Column("platform_ids", sa.Text),
    sa.Column("platform_pid", sa.String(64)),
    # The browser's entry (a random id its first page put in its cookie): one row per entry,
    # so that a replayed, shared or raced cookie makes no second participant.
    sa.Column("entry", sa.String(32)),
    # The device check's measurements (JSON) and why the app screened the participant out.
    sa.Column("device", sa.Text),
    sa.Column("screen_out_reason", sa.String(200)),
    sa.Index("ix_participants_state_condition", "state", "condition"),
    sa.Index("ux_participants_platform_pid", "platform_pid", unique=True),
    sa.Index("ux_participants_entry", "entry", unique=True),
)
# The unique indexes of each person once, made on databases of earlier versions too.
_ONCE = {"ux_participants_platform_pid": "platform_pid", "ux_participants_entry": "entry"}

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
            "entry": "VARCHAR(32)",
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
    for index, column in _ONCE.items():
        _unique_index(engine, index, column)


def _unique_index(engine: Engine, index: str, column: str) -> None:
    """Make ``index`` on participants(``column``); a database whose rows already repeat a
    value (made by a version before it) is refused, naming them."""
    with engine.begin() as conn:
        repeated = (
            conn.execute(
                sa.select(participants.c[column])
                .where(participants.c[column].is_not(None))
                .group_by(participants.c[column])
                .having(sa.func.count() > 1)
                .limit(5)
            )
            .scalars()
            .all()
        )
        if repeated:
            raise DatabaseMismatch(
                f"{engine.url.render_as_string(hide_password=True)}: participants repeat the "
                f"{column} {repeated} (a version before each-person-once made them); export "
                "the data and run the study on a new database"
            )
        conn.execute(
            sa.text(f"CREATE UNIQUE INDEX IF NOT EXISTS {index} ON participants ({column})")
        )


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
    with sqlite_lock(engine, write=True):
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
        stored = dict(conn.execute(sa.select(study.c.key, study.c.value)).all())
        have = {k: stored[k] for k in want if k in stored}  # (other keys: the app's state)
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
