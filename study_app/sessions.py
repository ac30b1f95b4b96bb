"""A participant's session in the database: consent's one transaction (the participant
stored, balanced assignment to a condition, the recorded trial order), and the catch trials'
screening rule."""

from __future__ import annotations

import json
from datetime import UTC, datetime, timedelta
from typing import Any

import sqlalchemy as sa
from sqlalchemy.engine import Connection

from study_app import db
from study_app.db import now_iso
from study_app.design import choose_condition, participant_seed, trial_order, with_catch_trials

__all__ = ["start_session", "catch_screen_out"]

# Places held per condition (the dropout rule): completed, or active and seen since `stale`.
_HOLDING = (
    sa.select(db.participants.c.condition, sa.func.count())
    .where(
        sa.or_(
            db.participants.c.state == db.State.COMPLETED,
            sa.and_(
                db.participants.c.state == db.State.ACTIVE,
                db.participants.c.last_seen_at >= sa.bindparam("stale"),
            ),
        )
    )
    .group_by(db.participants.c.condition)
)
_ASSIGN = (
    db.participants.update()
    .where(db.participants.c.id == sa.bindparam("pid"))
    .values(
        condition=sa.bindparam("condition"),
        seed=sa.bindparam("seed"),
        n_trials=sa.bindparam("n_trials"),
        trial_order=sa.bindparam("trial_order"),
    )
)


def start_session(conn: Connection, st, values: dict[str, Any]) -> int:
    """Consent, balanced assignment and the recorded trial order, in one transaction.
    Everything that does not depend on the other participants is made before (``values``,
    :attr:`StudyState.session_trials` of ``st``, the app's state): every submit of every
    worker waits while this transaction holds the write lock, and 100 participants may
    arrive within seconds. Returns the participant's id."""
    proto = st.protocol
    db.lock_for_assignment(conn)
    stale = now_iso(datetime.now(UTC) - timedelta(minutes=proto.assignment.stale_after_minutes))
    counts = dict(conn.execute(_HOLDING, {"stale": stale}).all())
    pid = db.inserted_id(conn.execute(db.participants.insert(), values))
    seed = participant_seed(st.seed, pid)
    condition = choose_condition(proto.levels(st.condition_factor), counts, seed)
    practice, trials, catch = st.session_trials[condition]
    measured = trial_order(trials, seed, proto.randomization.no_immediate_repeat)
    order = [practice, *with_catch_trials(measured, catch, seed)]
    conn.execute(
        _ASSIGN,
        {
            "pid": pid,
            "condition": condition,
            "seed": seed,
            "n_trials": len(order),
            "trial_order": json.dumps([t.order_key for t in order]),
        },
    )
    return pid


def catch_screen_out(conn: Connection, q, participant_id: int) -> str | None:
    """Why the catch trials answered so far screen this participant out, or None (the
    protocol's ``quality`` ``q``: more than ``max_catch_failures`` failed, ``screen_out``)."""
    if q.on_catch_failure != "screen_out":
        return None
    r = db.responses.c
    rows = (
        conn.execute(
            sa.select(r.catch_id, r.response_expression, r.intensity, r.appeal).where(
                r.participant_id == participant_id, r.catch_id.is_not(None)
            )
        )
        .mappings()
        .all()
    )
    failed = [row["catch_id"] for row in rows if not q.catch(row["catch_id"]).passed(row)]
    if len(failed) <= q.max_catch_failures:
        return None
    return (
        f"failed {len(failed)} of {len(rows)} catch trials ({', '.join(failed)}); "
        f"{q.max_catch_failures} allowed"
    )
