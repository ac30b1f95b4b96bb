"""The experimenter side: login, live dashboard, withdrawal with an audit trail, exports."""

from __future__ import annotations

import functools
import json
import math
import re
from datetime import UTC, datetime, timedelta

import sqlalchemy as sa
from flask import (
    Blueprint,
    Response,
    abort,
    current_app,
    g,
    redirect,
    render_template,
    request,
    session,
    url_for,
)
from werkzeug.security import check_password_hash, generate_password_hash

from study_app import db
from study_app.db import now_iso
from study_app.export import raw_csv, wide_csv
from study_app.security import login_required

__all__ = ["bp", "add_user"]

bp = Blueprint("admin", __name__, url_prefix="/admin")


def _state():
    return current_app.extensions["emostudy"]


def add_user(engine: sa.Engine, name: str, password: str) -> None:
    """Create an experimenter account (or reset its password); the password is hashed."""
    if not name or len(name) > 64 or not name.replace("_", "").replace("-", "").isalnum():
        raise ValueError(f"user name {name!r}: use 1-64 letters, digits, '-' or '_'")
    if len(password) < 10:
        raise ValueError("the password must have at least 10 characters")
    pw_hash = generate_password_hash(password)
    with db.writing(engine) as conn:
        u = db.users.c
        if conn.execute(sa.select(u.id).where(u.name == name)).first():
            # A reset ends every session of the account, wherever it was opened.
            conn.execute(
                db.users.update()
                .where(u.name == name)
                .values(password_hash=pw_hash, session_version=u.session_version + 1)
            )
            action = "reset-password"
        else:
            conn.execute(
                db.users.insert().values(name=name, password_hash=pw_hash, created_at=now_iso())
            )
            action = "add-user"
        _audit(conn, "cli", action, {"user": name})


def _audit(conn, actor: str, action: str, detail: dict) -> None:
    conn.execute(
        db.audit.insert().values(
            at=now_iso(), actor=actor, action=action, detail=json.dumps(detail, sort_keys=True)
        )
    )


@bp.before_app_request
def _load_user() -> None:
    g.user = None
    uid, version = session.get("user_id"), session.get("user_version")
    if isinstance(uid, int) and isinstance(version, int):
        with db.reading(_state().engine) as conn:
            user = conn.execute(sa.select(db.users).where(db.users.c.id == uid)).first()
        # A cookie made before a logout or a password reset no longer opens anything.
        if user is not None and user.session_version == version:
            g.user = user


# Login throttling: after FREE_FAILURES failures of one account or one address within
# FAILURE_WINDOW_S, each further attempt is refused (429) for a delay that doubles, up to
# MAX_LOCK_S; a success clears the account's and the address's count.
FREE_FAILURES, FAILURE_WINDOW_S, FIRST_LOCK_S, MAX_LOCK_S = 5, 900.0, 30.0, 900.0


def _throttle_keys(name: str) -> list[str]:
    return [f"user:{name[:64]}", f"addr:{request.remote_addr or '-'}"]


def _locked_for(conn, keys: list[str], now: float) -> float:
    """Seconds until every key may try again (0: now)."""
    f = db.login_failures.c
    rows = conn.execute(sa.select(f.locked_until).where(f.key.in_(keys))).all()
    return max([0.0, *(r.locked_until - now for r in rows)])


def _record_failure(conn, keys: list[str], now: float) -> None:
    f = db.login_failures.c
    for key in keys:
        row = conn.execute(sa.select(db.login_failures).where(f.key == key)).first()
        if row is None or now - row.first_at > FAILURE_WINDOW_S:
            conn.execute(db.login_failures.delete().where(f.key == key))
            conn.execute(
                db.login_failures.insert().values(
                    key=key, failures=1, first_at=now, locked_until=0.0
                )
            )
            continue
        failures = row.failures + 1
        lock = (
            0.0
            if failures <= FREE_FAILURES
            else min(MAX_LOCK_S, FIRST_LOCK_S * 2 ** (failures - FREE_FAILURES - 1))
        )
        conn.execute(
            db.login_failures.update()
            .where(f.key == key)
            .values(failures=failures, locked_until=now + lock if lock else 0.0)
        )


_NEXT = re.compile(r"/admin/[A-Za-z0-9_./-]*(\?[A-Za-z0-9_.=&%+-]*)?")


@functools.cache
def _unknown_user_hash() -> str:
    import secrets

    return generate_password_hash(secrets.token_urlsafe(16))


@bp.route("/login", methods=["GET", "POST"])
def login():
    import time

    error = None
    if request.method == "POST":
        name = request.form.get("name", "")
        keys, now = _throttle_keys(name), time.time()
        with db.writing(_state().engine) as conn:
            wait = _locked_for(conn, keys, now)
            user = conn.execute(sa.select(db.users).where(db.users.c.name == name)).first()
            if wait <= 0:
                # The attempt counts as a failure in the transaction that let it through,
                # so parallel attempts cannot all pass one check (a success clears it).
                _record_failure(conn, keys, now)
        if wait > 0:  # refused before the (costly, 130 ms) password hash is checked
            seconds = math.ceil(wait)
            resp = Response(
                f"too many failed logins; try again in {seconds} s\n",
                status=429,
                mimetype="text/plain",
            )
            resp.headers["Retry-After"] = str(seconds)
            return resp
        # An unknown name costs a password check too: its answer time tells nothing.
        stored = user.password_hash if user is not None else _unknown_user_hash()
        if not check_password_hash(stored, request.form.get("password", "")) or user is None:
            error = "Unknown user name or wrong password."
        else:
            with db.writing(_state().engine) as conn:
                conn.execute(db.login_failures.delete().where(db.login_failures.c.key.in_(keys)))
            session.clear()
            session["user_id"] = user.id
            session["user_version"] = user.session_version
            target = request.args.get("next", "")
            # Only our own admin pages, never another host (nor a header split by CR/LF).
            if not _NEXT.fullmatch(target):
                target = url_for(".dashboard")
            return redirect(target)
    with db.reading(_state().engine) as conn:
        has_users = conn.execute(sa.select(sa.func.count()).select_from(db.users)).scalar()
    return render_template(
        "admin_login.html", error=error, has_users=has_users
    ), 401 if error else 200


@bp.post("/logout")
def logout():
    """End this account's sessions everywhere (a saved copy of the cookie stops working)."""
    if g.get("user") is not None:
        with db.writing(_state().engine) as conn:
            u = db.users.c
            conn.execute(
                db.users.update()
                .where(u.id == g.user.id)
                .values(session_version=u.session_version + 1)
            )
            _audit(conn, g.user.name, "logout", {})
    session.pop("user_id", None)
    session.pop("user_version", None)
    return redirect(url_for(".login"))


def overview() -> dict:
    """Participants with state and progress, and the live balance of conditions."""
    st = _state()
    p = db.participants.c
    stale = now_iso(
        datetime.now(UTC) - timedelta(minutes=st.protocol.assignment.stale_after_minutes)
    )
    with db.reading(st.engine) as conn:
        rows = (
            conn.execute(
                sa.select(
                    p.code,
                    p.state,
                    p.condition,
                    p.language,
                    p.next_index,
                    p.n_trials,
                    p.created_at,
                    p.last_seen_at,
                    p.completed_at,
                    p.completion_code,
                    p.platform_ids,
                    p.screen_out_reason,
                ).order_by(p.id)
            )
            .mappings()
            .all()
        )
        n_responses = conn.execute(sa.select(sa.func.count()).select_from(db.responses)).scalar()
    people = []
    balance = {
        lv: {"active": 0, "stale": 0, "completed": 0, "withdrawn": 0}
        for lv in st.protocol.levels(st.condition_factor)
    }
    for r in rows:
        state = r["state"]
        if state == db.State.ACTIVE and r["last_seen_at"] < stale:
            state = "stale"
        if r["condition"] in balance and state in balance[r["condition"]]:
            balance[r["condition"]][state] += 1
        ids = json.loads(r["platform_ids"]) if r["platform_ids"] else {}
        people.append(
            {
                **{k: v for k, v in r.items() if k != "platform_ids"},
                "state": state,
                "answered": r["next_index"],
                "total": r["n_trials"],
                "platform_ids": ids,
            }
        )
    return {
        "participants": people,
        "balance": balance,
        "responses": n_responses,
        "declined": sum(r["state"] == db.State.DECLINED for r in rows),
        "screened_out": sum(r["state"] == db.State.SCREENED_OUT for r in rows),
        "stale_after_minutes": st.protocol.assignment.stale_after_minutes,
        "stimuli_problem": st.stimuli.status,
    }


@bp.get("/")
@login_required
def dashboard():
    return render_template("admin_dashboard.html", data=overview())


@bp.get("/participants.json")
@login_required
def participants_json():
    return overview()


@bp.post("/participants/<code>/withdraw")
@login_required
def withdraw(code: str):
    """Remove a participant's responses; the audit log keeps who, when and how many."""
    st = _state()
    p = db.participants.c
    with db.writing(st.engine) as conn:
        row = conn.execute(sa.select(db.participants).where(p.code == code)).first()
        if row is None:
            abort(404, description=f"no participant {code!r}")
        if row.state == db.State.WITHDRAWN:
            abort(409, description=f"participant {code} is already withdrawn")
        n = conn.execute(
            db.responses.delete().where(db.responses.c.participant_id == row.id)
        ).rowcount
        conn.execute(
            db.participants.update()
            .where(p.id == row.id)
            .values(state=db.State.WITHDRAWN, last_seen_at=now_iso())
        )
        _audit(
            conn,
            g.user.name,
            "withdraw",
            {
                "participant": code,
                "responses_removed": n,
                "previous_state": row.state,
                "reason": request.form.get("reason", "")[:500],
            },
        )
    return redirect(url_for(".dashboard"))


@bp.get("/audit.json")
@login_required
def audit_json():
    with db.reading(_state().engine) as conn:
        rows = conn.execute(sa.select(db.audit).order_by(db.audit.c.id)).mappings().all()
    return {"audit": [{**r, "detail": json.loads(r["detail"])} for r in rows]}


def _csv(text: str, name: str) -> Response:
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    protocol = _state().protocol
    return Response(
        text,
        mimetype="text/csv",
        headers={"Content-Disposition": f'attachment; filename="{protocol.id}-{name}-{stamp}.csv"'},
    )


@bp.get("/export/raw.csv")
@login_required
def export_raw():
    return _csv(raw_csv(_state().engine, _state().protocol), "raw")


@bp.get("/export/wide.csv")
@login_required
def export_wide():
    return _csv(wide_csv(_state().engine, _state().protocol), "wide")
