"""The participant's flow: welcome → information → (device check) → consent → assignment →
instructions → practice → trials (catch trials among them) → completion code. Each answer is
committed before the next trial is shown. Failing the protocol's checks screens out.
"""

from __future__ import annotations

import json
import re
import secrets
from datetime import UTC, datetime, timedelta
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
from study_app.design import choose_condition, participant_seed, trial_order, with_catch_trials
from study_app.texts import ui

__all__ = ["bp", "current_participant", "now_iso", "parse_answer", "AnswerError"]

bp = Blueprint("participant", __name__)
_MAX_EVENTS_CHARS = 4000

# The statements of the hot path, built once (building them per request cost more than
# running them).
_PARTICIPANT_FOR_UPDATE = (sa.select(db.participants)
                           .where(db.participants.c.id == sa.bindparam("pid")).with_for_update())
_INSERT_RESPONSE = db.responses.insert()
_ADVANCE = (db.participants.update().where(db.participants.c.id == sa.bindparam("pid"))
            .values(next_index=sa.bindparam("next_index"), last_seen_at=sa.bindparam("now"),
                    presented_at=sa.bindparam("now")))
_BY_TOKEN = db.FirstRow(sa.select(db.participants)
                        .where(db.participants.c.token == sa.bindparam("token")))
_SERVED = db.OneStatement(db.participants.update()
                          .where(db.participants.c.id == sa.bindparam("pid"))
                          .values(presented_at=sa.bindparam("now"),
                                  last_seen_at=sa.bindparam("now")))
# An answer to the current trial, stored only while it is the current one and not the last
# (the trigger of `db.create_tables` advances the participant): with SQLite, one statement
# under the write lock (`db.OneStatement`). Every other case takes the transaction in submit.
_ANSWER_COLUMNS = [c.name for c in db.responses.c if c.name not in ("id", "participant_id",
                                                                    "presented_at")]
_ANSWER_NOW = db.OneStatement(db.responses.insert().from_select(
    ["participant_id", "presented_at", *_ANSWER_COLUMNS],
    sa.select(db.participants.c.id,
              sa.func.coalesce(db.participants.c.presented_at, sa.bindparam("answered_at")),
              *(sa.bindparam(name, type_=db.responses.c[name].type) for name in _ANSWER_COLUMNS))
    .where(db.participants.c.id == sa.bindparam("pid"), db.participants.c.state == db.State.ACTIVE,
           db.participants.c.next_index == sa.bindparam("trial_index"),
           db.participants.c.n_trials > sa.bindparam("trial_index") + 1)))
# Places held per condition (the dropout rule): completed, or active and seen since `stale`.
_HOLDING = (sa.select(db.participants.c.condition, sa.func.count())
            .where(sa.or_(db.participants.c.state == db.State.COMPLETED,
                          sa.and_(db.participants.c.state == db.State.ACTIVE,
                                  db.participants.c.last_seen_at >= sa.bindparam("stale"))))
            .group_by(db.participants.c.condition))
_ASSIGN = (db.participants.update().where(db.participants.c.id == sa.bindparam("pid"))
           .values(condition=sa.bindparam("condition"), seed=sa.bindparam("seed"),
                   n_trials=sa.bindparam("n_trials"),
                   trial_order=sa.bindparam("trial_order")))


def _state():
    return current_app.extensions["emostudy"]


def now_iso(t: datetime | None = None) -> str:
    """UTC, fixed width, so that stored times also sort as text."""
    return (t or datetime.now(UTC)).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def _lang() -> str:
    langs = _state().protocol.languages
    return session.get("lang") if session.get("lang") in langs else langs[0]


@bp.app_context_processor
def _inject() -> dict[str, Any]:
    lang = _lang()
    langs = _state().protocol.languages

    def local(text: dict[str, str]) -> str:
        return text.get(lang) or next(iter(text.values()))

    other = next((x for x in langs if x != lang), None)
    return {"t": ui(lang), "lang": lang, "other_lang": other, "local": local,
            "protocol": _state().protocol}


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
    return _state().order_stimuli(p.trial_order) if p is not None and p.trial_order \
        else frozenset()


_PLATFORM_ID = re.compile(r"[A-Za-z0-9_-]{1,64}")


def _platform_entry() -> None:
    """Take the recruitment platform's ids from the entry URL: each is validated (400 naming
    it otherwise) and kept in the cookie until consent stores them. A participant whose
    platform id has a session already resumes it (no second session)."""
    names = _state().protocol.recruitment.id_names
    given = {n: request.args[n] for n in names if n in request.args}
    if not given:
        return
    for name, value in given.items():
        if not _PLATFORM_ID.fullmatch(value):
            abort(400, description=f"field '{name}': {value[:70]!r} is not a platform id "
                                   "(1-64 letters, digits, '-' or '_')")
    session["platform"] = given
    pid = given.get(names[0])
    if pid is None:
        return
    pt = db.participants.c
    with db.reading(_state().engine) as conn:
        row = conn.execute(sa.select(pt.token).where(
            pt.platform_pid == pid,
            pt.state.in_((db.State.ACTIVE, db.State.COMPLETED, db.State.SCREENED_OUT)))
            .order_by(pt.id)).first()
    if row is not None:
        session.permanent = True
        session["ptoken"] = row.token
        g.pop("participant", None)


@bp.get("/")
def welcome():
    _platform_entry()
    lang = request.args.get("lang")
    if lang is not None:
        if lang not in _state().protocol.languages:
            abort(400, description=f"unknown language {lang!r}; this study offers "
                                   f"{list(_state().protocol.languages)}")
        session["lang"] = lang
        return redirect(url_for(".welcome"))
    p = current_participant()
    resumable = p is not None and p.state == db.State.ACTIVE
    return render_template("welcome.html", resumable=resumable,
                           ready=_state().stimuli.ready)


@bp.get("/info")
def info():
    return render_template("info.html")


@bp.get("/consent")
def consent():
    if not _state().stimuli.ready:
        return render_template("closed.html"), 503
    p = current_participant()
    if p is not None and p.state in (db.State.ACTIVE, db.State.COMPLETED):
        return redirect(url_for(".trial"))
    if p is not None and p.state == db.State.SCREENED_OUT:
        return redirect(url_for(".screened_out"))
    if _state().protocol.quality.device is not None and "device" not in session:
        return redirect(url_for(".check"))
    return render_template("consent.html")


@bp.post("/consent")
def consent_post():
    st = _state()
    if not st.stimuli.ready:
        return render_template("closed.html"), 503
    p = current_participant()
    if p is not None and p.state in (db.State.ACTIVE, db.State.COMPLETED):
        return redirect(url_for(".trial"))  # a second click on "I agree" assigns nothing new
    if p is not None and p.state == db.State.SCREENED_OUT:
        return redirect(url_for(".screened_out"))
    if st.protocol.quality.device is not None and "device" not in session:
        abort(409, description="the device check comes before consent")
    decision = request.form.get("decision")
    if decision not in ("agree", "decline"):
        abort(400, description="field 'decision' must be 'agree' or 'decline'")
    token = secrets.token_urlsafe(32)
    if decision == "decline":
        values = _participant_values(token, state=db.State.DECLINED)
    else:
        values = _participant_values(token, state=db.State.ACTIVE, consent_at=now_iso(),
                                     consent_version=str(st.protocol.consent["version"]))
    with db.writing(st.engine) as conn:
        if decision == "decline":
            _insert_participant(conn, values)
        else:
            _start_session(conn, values)
    session.permanent = True
    session["ptoken"] = token
    screenout = st.protocol.recruitment.screenout_url
    if decision == "decline" and screenout:
        return redirect(screenout)              # back to the platform, not counted
    return redirect(url_for(".declined" if decision == "decline" else ".instructions"))


def _participant_values(token: str, state: str, **values: Any) -> dict[str, Any]:
    """A new participant's row, made before the write lock is taken."""
    now = now_iso()
    ids = session.get("platform") or {}
    names = _state().protocol.recruitment.id_names
    return {"code": "P" + secrets.token_hex(5), "token": token, "state": state,
            "language": _lang(), "created_at": now, "last_seen_at": now,
            "platform_ids": json.dumps(ids) if ids else None,
            "platform_pid": ids.get(names[0]) if names else None,
            "device": json.dumps(session["device"]) if "device" in session else None,
            **values}


def _insert_participant(conn: Connection, values: dict[str, Any]) -> int:
    return conn.execute(db.participants.insert(), values).inserted_primary_key[0]


def _start_session(conn: Connection, values: dict[str, Any]) -> None:
    """Consent, balanced assignment and the recorded trial order, in one transaction.
    Everything that does not depend on the other participants is made before (``values``,
    :attr:`StudyState.session_trials`): every submit of every worker waits while this
    transaction holds the write lock, and 100 participants may arrive within seconds."""
    st = _state()
    proto = st.protocol
    db.lock_for_assignment(conn)
    stale = now_iso(datetime.now(UTC) - timedelta(minutes=proto.assignment.stale_after_minutes))
    counts = dict(conn.execute(_HOLDING, {"stale": stale}).all())
    pid = _insert_participant(conn, values)
    seed = participant_seed(st.seed, pid)
    condition = choose_condition(proto.levels(st.condition_factor), counts, seed)
    practice, trials, catch = st.session_trials[condition]
    measured = trial_order(trials, seed, proto.randomization.no_immediate_repeat)
    order = [practice, *with_catch_trials(measured, catch, seed)]
    conn.execute(_ASSIGN, {"pid": pid, "condition": condition, "seed": seed,
                           "n_trials": len(order),
                           "trial_order": json.dumps([t.order_key for t in order])})


@bp.get("/check")
def check():
    """The device check (protocol ``quality.device``): the page measures the window and
    plays one of the study's clips, then posts what it found."""
    st = _state()
    device = st.protocol.quality.device
    if device is None:
        return redirect(url_for(".consent"))
    if not st.stimuli.ready:
        return render_template("closed.html"), 503
    p = current_participant()
    if p is not None:
        return redirect(url_for(".consent"))
    src = url_for("stimuli.serve", key=st.stimuli.key(st.check_video)) \
        if st.check_video else None
    return render_template("check.html", device=device, src=src)


def _device_problems(measured: dict[str, Any]) -> list[str]:
    device = _state().protocol.quality.device
    out = []
    if measured["width"] < device.min_width or measured["height"] < device.min_height:
        out.append(f"window {measured['width']}x{measured['height']} is smaller than "
                   f"{device.min_width}x{device.min_height}")
    if device.video and measured["video"] != "played":
        out.append(f"the study's video did not play ({measured['video']})")
    return out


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
    try:
        measured = {name: ascii_whole(request.form.get(name, ""), name, 0, 100_000)
                    for name in ("width", "height")}
    except AnswerError as exc:
        abort(400, description=str(exc))
    video = request.form.get("video", "")
    if video not in ("played", "failed", "timeout", "unsupported", "skipped"):
        abort(400, description=f"field 'video': {video[:20]!r} is not one of played, failed, "
                               "timeout, unsupported, skipped")
    measured["video"] = video
    session["device"] = measured
    problems = _device_problems(measured)
    if not problems:
        return redirect(url_for(".consent"))
    values = _participant_values(secrets.token_urlsafe(32), state=db.State.SCREENED_OUT,
                                 screen_out_reason="device check: "
                                 + "; ".join(problems)[:180])
    with db.writing(st.engine) as conn:
        _insert_participant(conn, values)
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
    return {"index": index, "measured": len(order) - 1, "practice": index == 0,
            "instruction": instruction and (instruction.get(lang)
                                            or next(iter(instruction.values()))),
            "kind": entry.kind, "mime": entry.mime, "width": entry.width,
            "height": entry.height,
            "src": url_for("stimuli.serve", key=store.key(t.stimulus_id)),
            "next_src": url_for("stimuli.serve", key=nxt) if nxt else None,
            "progress": round(index / len(order), 4)}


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
    if _SERVED(engine, pid=p.id, now=now) is None:             # not SQLite
        with db.writing(engine) as conn:
            conn.execute(_SERVED.stmt, {"pid": p.id, "now": now})
    return render_template("trial.html", trial=trial_payload(p, p.next_index),
                           questions=_state().protocol.questions)


class AnswerError(ValueError):
    def __init__(self, field: str, message: str):
        super().__init__(f"field '{field}': {message}")
        self.field = field


_WHOLE = re.compile(r"[0-9]{1,9}")                 # ASCII digits only: no '²', no '٣'
_DECIMAL = re.compile(r"-?[0-9]{1,9}(\.[0-9]{1,6})?")   # a sign, to say "outside"


def ascii_whole(raw: str, field: str, lo: int, hi: int) -> int:
    """``raw`` as a whole number in ``lo..hi``, written in ASCII digits (str.isdigit and
    int() accept other scripts' digits and superscripts), else an :class:`AnswerError`."""
    if not _WHOLE.fullmatch(raw) or not lo <= int(raw) <= hi:
        raise AnswerError(field, f"{raw[:20]!r} is not a whole number in {lo}..{hi}")
    return int(raw)


def parse_answer(form, protocol) -> dict[str, Any]:
    """The submitted answer, typed and checked against the protocol's questions."""
    out: dict[str, Any] = {}
    for q in protocol.questions:
        raw = (form.get(q.id) or "").strip()
        if not raw:
            raise AnswerError(q.id, "is missing; answer all three questions")
        if q.type == "choice":
            if raw not in {o.value for o in q.options}:
                raise AnswerError(q.id, f"{raw!r} is not one of the options")
            out[q.id] = raw
        else:
            out[q.id] = ascii_whole(raw, q.id, q.min, q.max)
    for name, required in (("rt_ms", True), ("video_started_ms", False)):
        raw = (form.get(name) or "").strip()
        if not raw:
            if required:
                raise AnswerError(name, "is missing (this study needs JavaScript)")
            out[name] = None
            continue
        if not _DECIMAL.fullmatch(raw):
            raise AnswerError(name, f"{raw[:20]!r} is not a number of milliseconds")
        value = float(raw)
        if not 0 <= value < 86_400_000:
            raise AnswerError(name, f"{raw!r} is outside 0..86400000 ms")
        out[name] = round(value, 1)
    events = form.get("playback_events") or ""
    if len(events) > _MAX_EVENTS_CHARS:
        raise AnswerError("playback_events", f"longer than {_MAX_EVENTS_CHARS} characters")
    out["playback_events"] = events or None
    err = (form.get("playback_error") or "false").lower()
    if err not in ("true", "false"):
        raise AnswerError("playback_error", f"{err!r} is not true/false")
    out["playback_error"] = err == "true"
    return out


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
        return {"trial_index": index, "stimulus_id": t.stimulus_id, "practice": index == 0,
                "role": t.role, "character": t.character, "method": t.method,
                "emotion": t.emotion, "actor": t.actor, "kind": t.kind, "answered_at": now,
                "catch_id": t.catch_id, **answer}

    # The usual answer: the current trial, not a catch trial (its answer may screen out),
    # not the last (it completes the session). Stored by one statement, or not at all.
    if (t is not None and not t.catch_id and index == p.next_index
            and index + 1 < p.n_trials
            and _ANSWER_NOW(st.engine, pid=p.id, **stored_values(now_iso())) == 1):
        return _acknowledge(p, wants_json, stored=True, next_index=index + 1)
    stored = screened = False
    with db.writing(st.engine) as conn:
        row = conn.execute(_PARTICIPANT_FOR_UPDATE, {"pid": p.id}).first()
        closed = (db.State.COMPLETED, db.State.SCREENED_OUT)
        if row.state != db.State.ACTIVE and not (row.state in closed and index < row.next_index):
            abort(409, description="this session is not open for answers")
        if index > row.next_index or index >= row.n_trials:
            abort(409, description=f"trial {index} is not the current trial "
                                   f"({row.next_index}); reload the page")
        if index == row.next_index:
            now = now_iso()
            conn.execute(_INSERT_RESPONSE, {"participant_id": row.id,
                                            "presented_at": row.presented_at or now,
                                            **stored_values(now)})
            reason = _catch_screen_out(conn, row.id) if t.catch_id else None
            if reason is not None:
                conn.execute(db.participants.update().where(db.participants.c.id == row.id)
                             .values(next_index=index + 1, last_seen_at=now,
                                     state=db.State.SCREENED_OUT, screen_out_reason=reason))
                screened = True
            elif index + 1 < row.n_trials:
                conn.execute(_ADVANCE, {"pid": row.id, "next_index": index + 1, "now": now})
            else:
                conn.execute(db.participants.update().where(db.participants.c.id == row.id)
                             .values(next_index=index + 1, last_seen_at=now, presented_at=now,
                                     state=db.State.COMPLETED, completed_at=now,
                                     completion_code=secrets.token_hex(4).upper()))
            stored = True
            next_index = index + 1
        else:
            next_index = row.next_index
            screened = row.state == db.State.SCREENED_OUT
    return _acknowledge(row, wants_json, stored, next_index, screened)


def _acknowledge(p: Row, wants_json: bool, stored: bool, next_index: int,
                 screened: bool = False):
    """The answer to a stored (or already stored) answer: the next trial, or where to go."""
    if not wants_json:
        return redirect(url_for(".trial"))
    if screened:
        return jsonify(ok=True, stored=stored, done=True, done_url=url_for(".screened_out"),
                       next=None)
    done = next_index >= p.n_trials
    return jsonify(ok=True, stored=stored, done=done, done_url=url_for(".done"),
                   next=None if done else trial_payload(p, next_index))


def _catch_screen_out(conn: Connection, participant_id: int) -> str | None:
    """Why the catch trials answered so far screen this participant out, or None (the
    protocol's ``quality``: more than ``max_catch_failures`` failed, ``screen_out``)."""
    q = _state().protocol.quality
    if q.on_catch_failure != "screen_out":
        return None
    r = db.responses.c
    rows = conn.execute(sa.select(r.catch_id, r.response_expression, r.intensity, r.appeal)
                        .where(r.participant_id == participant_id, r.catch_id.is_not(None))
                        ).mappings().all()
    failed = [row["catch_id"] for row in rows if not q.catch(row["catch_id"]).passed(row)]
    if len(failed) <= q.max_catch_failures:
        return None
    return (f"failed {len(failed)} of {len(rows)} catch trials ({', '.join(failed)}); "
            f"{q.max_catch_failures} allowed")


@bp.get("/done")
def done():
    p = current_participant()
    if p is None or p.state != db.State.COMPLETED:
        return redirect(url_for(".welcome"))
    completion = _state().protocol.recruitment.completion_url
    if completion:                              # back to the platform, with the code
        return redirect(completion.replace("{code}", p.completion_code))
    return render_template("done.html", code=p.completion_code)


@bp.get("/healthz")
def healthz():
    """For process supervisors and the tests: up, and whether sessions can start."""
    store = _state().stimuli
    body = {"ok": not store.changed, "sessions_open": store.ready, "problem": store.status}
    # Files changed under a running server: take it out of rotation (they are not served).
    return (body, 503) if store.changed else body
