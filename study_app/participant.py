"""The participant's flow, one route per page, in the order a session goes (one module over
450 lines so that the flow reads top to bottom; forms.py and sessions.py hold its checks):
welcome → information → (device check) → consent → assignment → instructions → practice →
trials (catch trials among them) → completion code. Each answer is committed before the next
trial is shown. Failing the protocol's checks screens out.
"""

from __future__ import annotations

import json
import re
import secrets
from typing import Any

import sqlalchemy as sa
from flask import (
    Blueprint,
    abort,
    current_app,
    g,
    jsonify,
    redirect,
    render_template,
    request,
    session,
    url_for,
)
from sqlalchemy.engine import Connection, Row

from study_app import db
from study_app.db import now_iso
from study_app.forms import AnswerError, ascii_whole, device_problems, parse_answer, parse_device
from study_app.sessions import catch_screen_out, start_session
from study_app.texts import ui

__all__ = ["bp", "current_participant", "participant_stimuli"]

bp = Blueprint("participant", __name__)

# The statements of the hot path, built once (building them per request cost more than
# running them).
_PARTICIPANT_FOR_UPDATE = (
    sa.select(db.participants).where(db.participants.c.id == sa.bindparam("pid")).with_for_update()
)
_INSERT_RESPONSE = db.responses.insert()
_ADVANCE = (
    db.participants.update()
    .where(db.participants.c.id == sa.bindparam("pid"))
    .values(
        next_index=sa.bindparam("next_index"),
        last_seen_at=sa.bindparam("now"),
        presented_at=sa.bindparam("now"),
    )
)
_BY_TOKEN = db.FirstRow(
    sa.select(db.participants).where(db.participants.c.token == sa.bindparam("token"))
)
_SERVED = db.OneStatement(
    db.participants.update()
    .where(db.participants.c.id == sa.bindparam("pid"))
    .values(presented_at=sa.bindparam("now"), last_seen_at=sa.bindparam("now"))
)
# An answer to the current trial, stored only while it is the current one and not the last
# (the trigger of `db.create_tables` advances the participant): with SQLite, one statement
# under the write lock (`db.OneStatement`). Every other case takes the transaction in submit.
_ANSWER_COLUMNS = [
    c.name for c in db.responses.c if c.name not in ("id", "participant_id", "presented_at")
]
_ANSWER_NOW = db.OneStatement(
    db.responses.insert().from_select(
        ["participant_id", "presented_at", *_ANSWER_COLUMNS],
        sa.select(
            db.participants.c.id,
            sa.func.coalesce(db.participants.c.presented_at, sa.bindparam("answered_at")),
            *(sa.bindparam(name, type_=db.responses.c[name].type) for name in _ANSWER_COLUMNS),
        ).where(
            db.participants.c.id == sa.bindparam("pid"),
            db.participants.c.state == db.State.ACTIVE,
            db.participants.c.next_index == sa.bindparam("trial_index"),
            db.participants.c.n_trials > sa.bindparam("trial_index") + 1,
        ),
    )
)


def _state():
    return current_app.extensions["emostudy"]


def _lang() -> str:
    langs = _state().protocol.languages
    chosen = session.get("lang")
    return chosen if isinstance(chosen, str) and chosen in langs else langs[0]


@bp.app_context_processor
def _inject() -> dict[str, Any]:
    lang = _lang()
    langs = _state().protocol.languages

    def local(text: dict[str, str]) -> str:
        return text.get(lang) or next(iter(text.values()))

    other = next((x for x in langs if x != lang), None)
    return {
        "t": ui(lang),
        "lang": lang,
        "other_lang": other,
        "local": local,
        "protocol": _state().protocol,
    }


def current_participant() -> Row | None:
    """The participant of this browser's cookie, or None; cached for the request."""
    if "participant" not in g:
        token = session.get("ptoken")
        row = None
        if isinstance(token, str):
            row = _BY_TOKEN(_state().engine, token=token)
        g.participant = row
    return g.participant


def participant_stimuli(p: Row | None) -> frozenset[str]:
    """The stimulus ids of ``p``'s trial order (none before consent)."""
    return _state().order_stimuli(p.trial_order) if p is not None and p.trial_order else frozenset()


_PLATFORM_ID = re.compile(r"[A-Za-z0-9_-]{1,64}")


def _entry() -> str:
    """This browser's entry: a random id its first page puts in its cookie. The one
    participant row the browser may make stores it in a unique column, so a replayed,
    shared or raced cookie makes no second session (the database decides, not the cookie)."""
    entry = session.get("entry")
    if not isinstance(entry, str):
        entry = session["entry"] = secrets.token_urlsafe(16)
    return entry


def _platform_entry() -> None:
    """Take the recruitment platform's ids from the entry URL: each is validated (400 naming
    it otherwise) and kept in the cookie until consent stores them (one participant per
    platform id, a unique column). An id is never a key: a browser that holds a session is
    not switched to another id's (409), and another browser resumes an id's session only
    with every id the platform gave that session (Prolific's SESSION_ID, MTurk's
    assignmentId), which a stranger who knows the participant's id does not have."""
    names = _state().protocol.recruitment.id_names
    given = {n: request.args[n] for n in names if n in request.args}
    if not given:
        return
    for name, value in given.items():
        if not _PLATFORM_ID.fullmatch(value):
            abort(
                400,
                description=f"field '{name}': {value[:70]!r} is not a platform id "
                "(1-64 letters, digits, '-' or '_')",
            )
    pid = given.get(names[0])
    p = current_participant()
    if p is not None:
        if pid is not None and p.platform_pid != pid:
            abort(409, description=ui(_lang())["other_session"])
        return
    session["platform"] = given
    if pid is None or len(names) < 2 or set(given) != set(names):
        return
    pt = db.participants.c
    with db.reading(_state().engine) as conn:
        row = conn.execute(
            sa.select(pt.token, pt.platform_ids).where(
                pt.platform_pid == pid,
                pt.state.in_((db.State.ACTIVE, db.State.COMPLETED, db.State.SCREENED_OUT)),
            )
        ).first()
    if row is not None and json.loads(row.platform_ids or "{}") == given:
        session.permanent = True
        session["ptoken"] = row.token
        g.pop("participant", None)


def _insert_once(insert) -> None:
    """Run ``insert(conn)`` (a participant's first row) in one write transaction; 409 when
    this browser's entry or its platform id has made one already."""
    try:
        with db.writing(_state().engine) as conn:
            insert(conn)
    except sa.exc.IntegrityError:
        abort(409, description=ui(_lang())["taken_part"])


def _answered_consent(p: Row | None) -> bool:
    # Declined or withdrawn: the consent form is answered once per session.
    return p is not None and p.state in (db.State.DECLINED, db.State.WITHDRAWN)


@bp.get("/")
def welcome():
    _platform_entry()
    _entry()
    lang = request.args.get("lang")
    if lang is not None:
        if lang not in _state().protocol.languages:
            abort(
                400,
                description=f"unknown language {lang!r}; this study offers "
                f"{list(_state().protocol.languages)}",
            )
        session["lang"] = lang
        return redirect(url_for(".welcome"))
    p = current_participant()
    resumable = p is not None and p.state == db.State.ACTIVE
    return render_template("welcome.html", resumable=resumable, ready=_state().sessions_open())


@bp.get("/info")
def info():
    _entry()
    return render_template("info.html")


@bp.get("/consent")
def consent():
    if not _state().sessions_open():
        return render_template("closed.html"), 503
    p = current_participant()
    if p is not None and p.state in (db.State.ACTIVE, db.State.COMPLETED):
        return redirect(url_for(".trial"))
    if p is not None and p.state == db.State.SCREENED_OUT:
        return redirect(url_for(".screened_out"))
    if _answered_consent(p):
        abort(409, description=ui(_lang())["taken_part"])
    if _state().protocol.quality.device is not None and "device" not in session:
        return redirect(url_for(".check"))
    _entry()
    return render_template("consent.html")


@bp.post("/consent")
def consent_post():
    st = _state()
    if not st.sessions_open():
        return render_template("closed.html"), 503
    p = current_participant()
    if p is not None and p.state in (db.State.ACTIVE, db.State.COMPLETED):
        return redirect(url_for(".trial"))  # a second click on "I agree" assigns nothing new
    if p is not None and p.state == db.State.SCREENED_OUT:
        return redirect(url_for(".screened_out"))
    if _answered_consent(p):
        abort(409, description=ui(_lang())["taken_part"])
    if not isinstance(session.get("entry"), str):
        abort(409, description="start from the study's first page")
    if st.protocol.quality.device is not None and "device" not in session:
        abort(409, description="the device check comes before consent")
    decision = request.form.get("decision")
    if decision not in ("agree", "decline"):
        abort(400, description="field 'decision' must be 'agree' or 'decline'")
    token = secrets.token_urlsafe(32)
    if decision == "decline":
        values = _participant_values(token, state=db.State.DECLINED)
    else:
        values = _participant_values(
            token,
            state=db.State.ACTIVE,
            consent_at=now_iso(),
            consent_version=str(st.protocol.consent["version"]),
        )
    if decision == "decline":
        _insert_once(lambda conn: _insert_participant(conn, values))
    else:
        _insert_once(lambda conn: start_session(conn, st, values))
    session.permanent = True
    session["ptoken"] = token
    screenout = st.protocol.recruitment.screenout_url
    if decision == "decline" and screenout:
        return redirect(screenout)  # back to the platform, not counted
    return redirect(url_for(".declined" if decision == "decline" else ".instructions"))


def _participant_values(token: str, state: str, **values: Any) -> dict[str, Any]:
    """A new participant's row, made before the write lock is taken."""
    now = now_iso()
    ids = session.get("platform") or {}
    names = _state().protocol.recruitment.id_names
    return {
        "code": "P" + secrets.token_hex(5),
        "token": token,
        "state": state,
        "language": _lang(),
        "created_at": now,
        "last_seen_at": now,
        "platform_ids": json.dumps(ids) if ids else None,
        "platform_pid": ids.get(names[0]) if names else None,
        "device": json.dumps(session["device"]) if "device" in session else None,
        "entry": session.get("entry"),
        **values,
    }


def _insert_participant(conn: Connection, values: dict[str, Any]) -> int:
    return db.inserted_id(conn.execute(db.participants.insert(), values))


@bp.get("/check")
def check():
    """The device check (protocol ``quality.device``): the page measures the window and
    plays one of the study's clips, then posts what it found."""
    st = _state()
    device = st.protocol.quality.device
    if device is None:
        return redirect(url_for(".consent"))
    if not st.sessions_open():
        return render_template("closed.html"), 503
    p = current_participant()
    if p is not None:
        return redirect(url_for(".consent"))
    _entry()
    src = url_for("stimuli.serve", key=st.stimuli.key(st.check_video)) if st.check_video else None
    return render_template("check.html", device=device, src=src)


@bp.post("/check")
def check_post():
    """Store what the device check measured in the cookie (consent stores it with the
    participant); a device that fails it is screened out. The browser can lie: this keeps
    honest participants with unsuitable devices out, it authenticates nothing."""
    st = _state()
    if st.protocol.quality.device is None:
        abort(404)
    if current_participant() is not None:
        return redirect(url_for(".consent"))
    if not isinstance(session.get("entry"), str):
        abort(409, description="start from the study's first page")
    try:
        measured = parse_device(request.form)
    except AnswerError as exc:
        abort(400, description=str(exc))
    session["device"] = measured
    problems = device_problems(measured, st.protocol.quality.device)
    if not problems:
        return redirect(url_for(".consent"))
    values = _participant_values(
        secrets.token_urlsafe(32),
        state=db.State.SCREENED_OUT,
        screen_out_reason="device check: " + "; ".join(problems)[:180],
    )
    _insert_once(lambda conn: _insert_participant(conn, values))
    session.permanent = True
    session["ptoken"] = values["token"]
    return redirect(url_for(".screened_out"))


@bp.get("/screened-out")
def screened_out():
    """A participant the protocol's checks screened out: back to the platform's screen-out
    URL, or a page that says so."""
    p = current_participant()
    if p is None or p.state != db.State.SCREENED_OUT:
        return redirect(url_for(".welcome"))
    url = _state().protocol.recruitment.screenout_url
    if url:
        return redirect(url)
    return render_template("screened_out.html", reason=p.screen_out_reason)


@bp.get("/declined")
def declined():
    return render_template("declined.html")


@bp.get("/instructions")
def instructions():
    p = current_participant()
    if p is None or p.state != db.State.ACTIVE:
        return redirect(url_for(".welcome"))
    return render_template("instructions.html")


def trial_payload(p: Row, index: int) -> dict[str, Any]:
    """What the page shows for trial ``index``: no id, method or emotion, only an opaque URL."""
    st = _state()
    store, trials = st.stimuli, st.trials_by_id
    order = json.loads(p.trial_order)
    t = trials[order[index]]
    entry = store.entry(t.stimulus_id)
    nxt = store.key(trials[order[index + 1]].stimulus_id) if index + 1 < len(order) else None
    instruction = st.protocol.quality.catch(t.catch_id).instruction if t.catch_id else None
    lang = _lang()
    return {
        "index": index,
        "measured": len(order) - 1,
        "practice": index == 0,
        "instruction": instruction and (instruction.get(lang) or next(iter(instruction.values()))),
        "kind": entry.kind,
        "mime": entry.mime,
        "width": entry.width,
        "height": entry.height,
        "src": url_for("stimuli.serve", key=store.key(t.stimulus_id)),
        "next_src": url_for("stimuli.serve", key=nxt) if nxt else None,
        "progress": round(index / len(order), 4),
    }


def _gate(p: Row | None):
    """Where a participant who may not answer now belongs, or None."""
    if p is None:
        return redirect(url_for(".welcome"))
    if p.state == db.State.COMPLETED:
        return redirect(url_for(".done"))
    if p.state == db.State.SCREENED_OUT:
        return redirect(url_for(".screened_out"))
    if p.state == db.State.WITHDRAWN:
        return render_template("error.html", error=None, message=ui(_lang())["withdrawn_body"])
    if p.state != db.State.ACTIVE:
        return redirect(url_for(".welcome"))
    return None


@bp.get("/trial")
def trial():
    p = current_participant()
    gate = _gate(p)
    if gate is not None:
        return gate
    engine, now = _state().engine, now_iso()
    if _SERVED(engine, pid=p.id, now=now) is None:  # not SQLite
        with db.writing(engine) as conn:
            conn.execute(_SERVED.stmt, {"pid": p.id, "now": now})
    return render_template(
        "trial.html", trial=trial_payload(p, p.next_index), questions=_state().protocol.questions
    )


@bp.post("/trial")
def submit():
    """Store one answer (once, however often it is sent), then acknowledge."""
    st = _state()
    p = current_participant()
    wants_json = request.accept_mimetypes.best == "application/json"
    gate = _gate(p)
    if gate is not None:
        if wants_json:
            abort(409, description="this session is not open for answers")
        return gate
    try:
        index = ascii_whole(request.form.get("trial_index", ""), "trial_index", 0, 999_999)
    except AnswerError as exc:
        abort(400, description=str(exc))
    try:
        answer = parse_answer(request.form, st.protocol)
    except AnswerError as exc:
        if wants_json:
            return jsonify(error=str(exc), field=exc.field, status=400), 400
        abort(400, description=str(exc))
    order = json.loads(p.trial_order)
    t = st.trials_by_id[order[index]] if index < len(order) else None

    def stored_values(now: str) -> dict[str, Any]:
        return {
            "trial_index": index,
            "stimulus_id": t.stimulus_id,
            "practice": index == 0,
            "role": t.role,
            "character": t.character,
            "method": t.method,
            "emotion": t.emotion,
            "actor": t.actor,
            "kind": t.kind,
            "answered_at": now,
            "catch_id": t.catch_id,
            **answer,
        }

    # The usual answer: the current trial, not a catch trial (its answer may screen out),
    # not the last (it completes the session). Stored by one statement, or not at all.
    if (
        t is not None
        and not t.catch_id
        and index == p.next_index
        and index + 1 < p.n_trials
        and _ANSWER_NOW(st.engine, pid=p.id, **stored_values(now_iso())) == 1
    ):
        return _acknowledge(p, wants_json, stored=True, next_index=index + 1)
    stored = screened = False
    with db.writing(st.engine) as conn:
        row = conn.execute(_PARTICIPANT_FOR_UPDATE, {"pid": p.id}).first()
        closed = (db.State.COMPLETED, db.State.SCREENED_OUT)
        if row.state != db.State.ACTIVE and not (row.state in closed and index < row.next_index):
            abort(409, description="this session is not open for answers")
        if index > row.next_index or index >= row.n_trials:
            abort(
                409,
                description=f"trial {index} is not the current trial "
                f"({row.next_index}); reload the page",
            )
        if index == row.next_index:
            now = now_iso()
            conn.execute(
                _INSERT_RESPONSE,
                {
                    "participant_id": row.id,
                    "presented_at": row.presented_at or now,
                    **stored_values(now),
                },
            )
            reason = catch_screen_out(conn, st.protocol.quality, row.id) if t.catch_id else None
            if reason is not None:
                conn.execute(
                    db.participants.update()
                    .where(db.participants.c.id == row.id)
                    .values(
                        next_index=index + 1,
                        last_seen_at=now,
                        state=db.State.SCREENED_OUT,
                        screen_out_reason=reason,
                    )
                )
                screened = True
            elif index + 1 < row.n_trials:
                conn.execute(_ADVANCE, {"pid": row.id, "next_index": index + 1, "now": now})
            else:
                conn.execute(
                    db.participants.update()
                    .where(db.participants.c.id == row.id)
                    .values(
                        next_index=index + 1,
                        last_seen_at=now,
                        presented_at=now,
                        state=db.State.COMPLETED,
                        completed_at=now,
                        completion_code=secrets.token_hex(4).upper(),
                    )
                )
            stored = True
            next_index = index + 1
        else:
            next_index = row.next_index
            screened = row.state == db.State.SCREENED_OUT
    return _acknowledge(row, wants_json, stored, next_index, screened)


def _acknowledge(p: Row, wants_json: bool, stored: bool, next_index: int, screened: bool = False):
    """The answer to a stored (or already stored) answer: the next trial, or where to go."""
    if not wants_json:
        return redirect(url_for(".trial"))
    if screened:
        return jsonify(
            ok=True, stored=stored, done=True, done_url=url_for(".screened_out"), next=None
        )
    done = next_index >= p.n_trials
    return jsonify(
        ok=True,
        stored=stored,
        done=done,
        done_url=url_for(".done"),
        next=None if done else trial_payload(p, next_index),
    )


@bp.get("/done")
def done():
    p = current_participant()
    if p is None or p.state != db.State.COMPLETED:
        return redirect(url_for(".welcome"))
    completion = _state().protocol.recruitment.completion_url
    if completion:  # back to the platform, with the code
        return redirect(completion.replace("{code}", p.completion_code))
    return render_template("done.html", code=p.completion_code)


@bp.get("/healthz")
def healthz():
    """For process supervisors and the tests: up, and whether sessions can start."""
    st = _state()
    store = st.stimuli
    open_ = st.sessions_open()
    body = {"ok": not store.changed, "sessions_open": open_, "problem": store.public_status}
    # Files changed under a running server: take it out of rotation (they are not served).
    return (body, 503) if store.changed else body
