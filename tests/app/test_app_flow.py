"""The participant flow through the test client, on SQLite and on PostgreSQL."""

from __future__ import annotations

import io
import json
from collections import Counter

import pandas as pd
import sqlalchemy as sa
from apphelpers import complete, consent, page, submit

from emostudy.rawcsv import RAW_COLUMNS, validate_raw
from study_app import db
from study_app.export import raw_csv, wide_csv


def _engine(app):
    return app.extensions["emostudy"].engine


def test_full_session_then_export(make_app, db_url, mm23):
    app = make_app(db_url)
    client = app.test_client()
    first, acks = complete(client)
    assert first.trial["practice"] and first.trial["index"] == 0
    assert len(acks) == 92 and acks[-1]["done"] and all(a["stored"] for a in acks)
    done = page(client.get("/done"))
    assert len(done.ids["completion-code"]) == 8

    raw = pd.read_csv(io.StringIO(raw_csv(_engine(app), mm23)), dtype=str, keep_default_na=False)
    assert list(raw.columns[: len(RAW_COLUMNS)]) == RAW_COLUMNS
    typed = validate_raw(raw, mm23)
    assert len(typed) == 92 and typed["practice"].sum() == 1
    assert typed.loc[typed["practice"], "trial_index"].tolist() == [0]
    media = typed["media"].iloc[0]
    assert sorted(typed.loc[~typed["practice"], "stimulus_id"]) == sorted(
        t.stimulus_id for t in mm23.trials(media)
    )
    assert Counter(typed.loc[~typed["practice"], "role"]) == {
        "human": 7,
        "primary": 21,
        "secondary": 63,
    }
    wide = pd.read_csv(io.StringIO(wide_csv(_engine(app), mm23)))
    assert wide.shape == (1, 2 + 3 * 91)
    assert wide.loc[0, "intensity_baseline_nova_anger"] == 5


def test_decline_stores_no_assignment(make_app, db_url):
    app = make_app(db_url)
    client = app.test_client()
    form = page(client.get("/consent"))
    resp = client.post(
        "/consent",
        data={"csrf_token": form.hidden["csrf_token"], "decision": "decline"},
        follow_redirects=True,
    )
    assert resp.status_code == 200 and "chose not to take part" in resp.get_data(as_text=True)
    with _engine(app).connect() as conn:
        row = conn.execute(sa.select(db.participants)).one()
    assert row.state == "declined" and row.condition is None and row.trial_order is None
    assert client.get("/trial").status_code == 302


def test_balanced_assignment_and_stale_rule(make_app, db_url):
    app = make_app(db_url)
    for _ in range(10):
        consent(app.test_client())
    engine = _engine(app)
    with engine.connect() as conn:
        counts = Counter(r.condition for r in conn.execute(sa.select(db.participants)))
    assert counts == {"video": 5, "image": 5}
    # Four video participants go idle past the stale limit: they no longer hold a place,
    # so the next four all go to video.
    with engine.begin() as conn:
        ids = [
            r.id
            for r in conn.execute(
                sa.select(db.participants.c.id).where(db.participants.c.condition == "video")
            ).all()[:4]
        ]
        conn.execute(
            db.participants.update()
            .where(db.participants.c.id.in_(ids))
            .values(last_seen_at="2000-01-01T00:00:00.000Z")
        )
    for _ in range(4):
        consent(app.test_client())
    with engine.connect() as conn:
        new = (
            conn.execute(
                sa.select(db.participants.c.condition)
                .order_by(db.participants.c.id.desc())
                .limit(4)
            )
            .scalars()
            .all()
        )
    assert new == ["video"] * 4


def test_order_is_seeded_recorded_and_resumes_after_restart(make_app, db_url, mm23):
    app = make_app(db_url, seed=11)
    client = app.test_client()
    _, acks = complete(client, n=30)
    with _engine(app).connect() as conn:
        row = conn.execute(sa.select(db.participants)).one()
    order = json.loads(row.trial_order)
    assert row.next_index == 30 and len(order) == 92
    assert order[0] == mm23.practice_trial(row.condition).stimulus_id
    # The order is a pure function of the recorded seed.
    from study_app.design import trial_order

    assert [t.stimulus_id for t in trial_order(mm23.trials(row.condition), row.seed)] == order[1:]
    # A "restarted server": a new app on the same database; the same cookie resumes at 30.
    app2 = make_app(db_url, seed=11)
    client2 = app2.test_client()
    client2.set_cookie("session", client.get_cookie("session").value)
    resumed = page(client2.get("/trial"))
    assert resumed.trial["index"] == 30
    assert "continue" in page(client2.get("/")).links
    # A consent repeated from this browser assigns nothing new.
    client2.post("/consent", data={"csrf_token": resumed.hidden["csrf_token"], "decision": "agree"})
    with _engine(app2).connect() as conn:
        assert conn.execute(sa.select(sa.func.count()).select_from(db.participants)).scalar() == 1


def test_double_submit_stores_once_and_order_is_enforced(make_app, db_url):
    app = make_app(db_url)
    client = app.test_client()
    first = consent(client)
    token, trial = first.hidden["csrf_token"], first.trial
    a = submit(client, token, trial, expression="fear")
    b = submit(client, token, trial, expression="happiness")  # the resend after a time-out
    assert a.status_code == b.status_code == 200
    assert a.get_json()["stored"] and not b.get_json()["stored"]
    assert a.get_json()["next"]["index"] == b.get_json()["next"]["index"] == 1
    skip = submit(client, token, {"index": 5})
    assert skip.status_code == 409 and "not the current trial" in skip.get_json()["error"]
    with _engine(app).connect() as conn:
        rows = conn.execute(sa.select(db.responses)).all()
    assert [(r.trial_index, r.response_expression) for r in rows] == [(0, "fear")]


def test_bad_fields_are_400_and_name_the_field(make_app, db_url):
    app = make_app(db_url)
    client = app.test_client()
    first = consent(client)
    token, trial = first.hidden["csrf_token"], first.trial
    cases = {
        "intensity": ("9", "not a whole number in 1..7"),
        "response_expression": ("joy", "not one of the options"),
        "rt_ms": ("-3", "outside"),
        "playback_error": ("maybe", "true/false"),
    }
    for field, (value, why) in cases.items():
        resp = (
            submit(client, token, trial, **{field: value})
            if field != "response_expression"
            else submit(client, token, trial, expression=value)
        )
        body = resp.get_json()
        assert resp.status_code == 400 and body["field"] == field and why in body["error"]
    resp = client.post(
        "/trial",
        data={"csrf_token": token, "trial_index": "0"},
        headers={"Accept": "application/json"},
    )
    assert resp.status_code == 400 and resp.get_json()["field"] == "response_expression"
    with _engine(app).connect() as conn:
        assert conn.execute(sa.select(sa.func.count()).select_from(db.responses)).scalar() == 0


def test_without_a_manifest_sessions_do_not_start(make_app, tmp_path, db_url):
    app = make_app(db_url, stimuli=tmp_path / "nowhere")
    client = app.test_client()
    health = client.get("/healthz").get_json()
    assert health["sessions_open"] is False and "emostudy stimuli build" in health["problem"]
    resp = client.get("/consent")
    assert resp.status_code == 503
    assert "not open" in resp.get_data(as_text=True)


def test_playback_events_are_recorded(make_app, db_url, mm23):
    app = make_app(db_url)
    client = app.test_client()
    first = consent(client)
    submit(
        client,
        first.hidden["csrf_token"],
        first.trial,
        playback_events="play@1;error:4@9",
        playback_error="true",
        video_started_ms="",
    )
    raw = pd.read_csv(io.StringIO(raw_csv(_engine(app), mm23)), dtype=str, keep_default_na=False)
    assert raw.loc[0, "playback_error"] == "true"
    assert raw.loc[0, "playback_events"] == "play@1;error:4@9"


def _stored(app) -> pd.DataFrame:
    with _engine(app).connect() as conn:
        rows = pd.DataFrame(conn.execute(sa.select(db.responses)).mappings().all())
    return rows.sort_values("trial_index").reset_index(drop=True)


def test_a_usual_answer_is_one_statement_and_stores_what_the_transaction_stores(
    make_app, tmp_path, monkeypatch
):
    """With SQLite, an answer that neither completes nor may screen out is one INSERT under
    the write lock (a trigger advances the participant): the same rows and the same
    participant as the transaction, which PostgreSQL and the other answers take."""
    from study_app import participant

    one = make_app(f"sqlite:///{tmp_path / 'one.sqlite'}")
    engine = _engine(one)
    statements: list[str] = []
    fairy = engine.raw_connection()
    fairy.driver_connection.set_trace_callback(statements.append)  # the write connection
    fairy.close()
    client = one.test_client()
    first = consent(client)
    statements.clear()
    ack = submit(client, first.hidden["csrf_token"], first.trial).get_json()
    assert ack["stored"] and ack["next"]["index"] == 1
    # (sqlite3 traces the statement again as each trigger step starts)
    assert [s.split()[0] for s in dict.fromkeys(statements)] == ["INSERT"]
    complete(one.test_client())  # a new participant, every trial

    monkeypatch.setattr(participant, "_ANSWER_NOW", lambda engine, **params: None)
    both = make_app(f"sqlite:///{tmp_path / 'transaction.sqlite'}")
    complete(both.test_client())

    quick, slow = _stored(one), _stored(both)
    quick = quick[quick.participant_id == quick.participant_id.max()].reset_index(drop=True)
    assert len(quick) == len(slow) == 92
    kept = [
        c
        for c in slow.columns
        if c
        not in (
            "id",
            "participant_id",
            "stimulus_id",
            "role",
            "character",
            "method",
            "emotion",
            "actor",
            "kind",
            "catch_id",
            "presented_at",
            "answered_at",
        )
    ]
    pd.testing.assert_frame_equal(quick[kept], slow[kept])
    for rows in (quick, slow):  # each trial was shown when the last was answered
        assert (
            rows.presented_at.iloc[1:].to_numpy() == rows.answered_at.iloc[:-1].to_numpy()
        ).all()
    with engine.connect() as conn:
        a = conn.execute(sa.select(db.participants).order_by(db.participants.c.id)).all()[-1]
    with _engine(both).connect() as conn:
        b = conn.execute(sa.select(db.participants)).one()
    # Each row holds its own trial's stimulus and levels, from the participant's order.
    trials = one.extensions["emostudy"].trials_by_id
    for rows, who in ((quick, a), (slow, b)):
        order = json.loads(who.trial_order)
        assert rows.stimulus_id.tolist() == order
        for row in rows.itertuples():
            t = trials[row.stimulus_id]
            assert (
                row.role,
                row.character,
                row.method,
                row.emotion,
                row.actor,
                row.kind,
                row.catch_id,
            ) == (t.role, t.character, t.method, t.emotion, t.actor, t.kind, t.catch_id), (
                row.trial_index
            )
    assert (
        (a.state, a.next_index, a.n_trials)
        == (b.state, b.next_index, b.n_trials)
        == ("completed", 92, 92)
    )


def test_one_answer_sent_at_once_from_many_threads_is_stored_once(make_app, tmp_path):
    import threading

    from study_app import participant

    app = make_app(f"sqlite:///{tmp_path / 'study.sqlite'}")
    engine = _engine(app)
    consent(app.test_client())
    with engine.connect() as conn:
        p = conn.execute(sa.select(db.participants)).one()
    values = {
        "trial_index": 0,
        "stimulus_id": "x",
        "practice": True,
        "role": "practice",
        "character": "nova",
        "method": "baseline",
        "emotion": "anger",
        "actor": "01",
        "kind": "image",
        "answered_at": "2026-12-24T00:00:00",
        "catch_id": None,
        "response_expression": "anger",
        "intensity": 5,
        "appeal": 4,
        "rt_ms": 1.0,
        "video_started_ms": None,
        "playback_events": None,
        "playback_error": False,
    }
    start, counts = threading.Barrier(8), []

    def send() -> None:
        start.wait()
        counts.append(participant._ANSWER_NOW(engine, pid=p.id, **values))

    threads = [threading.Thread(target=send) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(counts) == [0] * 7 + [1]
    with engine.connect() as conn:
        assert conn.execute(sa.select(sa.func.count()).select_from(db.responses)).scalar() == 1
        assert conn.execute(sa.select(db.participants.c.next_index)).scalar() == 1


def test_an_older_database_gets_the_answer_trigger(tmp_path, mm23):
    engine = db.make_engine(f"sqlite:///{tmp_path / 'old.sqlite'}")
    db.init_db(engine, mm23)
    with engine.begin() as conn:
        conn.exec_driver_sql("DROP TRIGGER answer_advances_participant")
    db.init_db(engine, mm23)  # what a newer app does at start
    with engine.connect() as conn:
        names = (
            conn.exec_driver_sql("SELECT name FROM sqlite_master WHERE type = 'trigger'")
            .scalars()
            .all()
        )
    assert names == ["answer_advances_participant"]


def test_the_page_header_names_the_study_by_its_title(make_app):
    from markupsafe import escape

    app = make_app()
    proto = app.extensions["emostudy"].protocol
    html = app.test_client().get("/").get_data(as_text=True)
    assert proto.title != proto.id
    assert f'<span class="study">{escape(proto.title)}</span>' in html
