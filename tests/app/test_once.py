"""Each person once, one session each (issue 47): a platform id is not a key to a session, a
browser mid-session is not switched to another id, and a replayed, shared or raced cookie
makes no second participant. The database decides (unique entry and platform id), not the
cookie."""

from __future__ import annotations

import threading

import pytest
import sqlalchemy as sa
from apphelpers import complete, page
from test_quality_checks import DEVICE, ENTRY, make, online_spec

from study_app import db

PID = "5f1a2b3c4d5e6f7a8b9c0d1e"


def _rows(app) -> list[dict]:
    with app.extensions["emostudy"].engine.connect() as conn:
        return [dict(r) for r in conn.execute(sa.select(db.participants)).mappings()]


def _consent_form(client, url: str = "/") -> str:
    """The pages up to the consent form (the device check passed, if any); its CSRF token."""
    page(client.get(url))
    return page(client.get("/consent")).hidden["csrf_token"]


def _agree(client, token: str):
    return client.post("/consent", data={"csrf_token": token, "decision": "agree"})


@pytest.fixture
def app(cards, tmp_path):
    return make(online_spec(), cards, tmp_path)


@pytest.mark.parametrize(
    "second",
    [
        f"/?PROLIFIC_PID={PID}",  # the participant id alone
        f"/?PROLIFIC_PID={PID}&STUDY_ID=study42&SESSION_ID=other",  # another session's id
    ],
)
def test_a_platform_id_alone_is_not_a_key_to_its_session(app, second):
    first = app.test_client()
    page(first.get(ENTRY))
    complete(first, n=3)
    stranger = app.test_client()
    welcome = stranger.get(second).get_data(as_text=True)
    assert 'id="start"' in welcome and 'id="continue"' not in welcome  # tells nothing
    trial = stranger.get("/trial")
    assert trial.status_code == 302 and trial.headers["Location"].endswith("/")
    assert stranger.get("/done").status_code == 302  # no completion code either
    resp = _agree(stranger, page(stranger.get("/consent")).hidden["csrf_token"])
    assert resp.status_code == 409 and "takes part once" in resp.get_data(as_text=True)
    assert len(_rows(app)) == 1


def test_every_id_of_the_session_resumes_it_in_another_browser(app):
    first = app.test_client()
    page(first.get(ENTRY))
    complete(first, n=3)
    again = app.test_client()
    page(again.get(ENTRY))  # PROLIFIC_PID, STUDY_ID and SESSION_ID, as the platform gave them
    assert page(again.get("/trial")).trial["index"] == 3
    assert len(_rows(app)) == 1


def test_a_browser_mid_session_is_not_switched_to_another_id(app):
    a, b = app.test_client(), app.test_client()
    page(a.get(ENTRY))
    complete(a, n=2)
    other = "/?PROLIFIC_PID=aaaabbbbccccdddd&STUDY_ID=study42&SESSION_ID=sess9"
    page(b.get(other))
    complete(b, n=1)
    resp = a.get(other)
    assert resp.status_code == 409 and "another participant" in resp.get_data(as_text=True)
    assert page(a.get("/trial")).trial["index"] == 2  # still its own session
    assert {r["platform_pid"] for r in _rows(app)} == {PID, "aaaabbbbccccdddd"}


def test_a_replayed_cookie_makes_no_second_session(make_app):
    app = make_app()
    first = app.test_client()
    token = _consent_form(first)
    cookie = first.get_cookie("session").value  # as it was before consent
    assert _agree(first, token).status_code == 302
    for _ in range(2):  # later, and from another browser
        replay = app.test_client()
        replay.set_cookie("session", cookie)
        assert _agree(replay, token).status_code == 409
    assert len(_rows(app)) == 1


def test_parallel_consents_with_one_cookie_make_one_participant(make_app):
    app = make_app()
    first = app.test_client()
    token = _consent_form(first)
    cookie = first.get_cookie("session").value
    codes: list[int] = []
    barrier = threading.Barrier(20)

    def post() -> None:
        client = app.test_client()
        client.set_cookie("session", cookie)
        barrier.wait(timeout=10)
        codes.append(_agree(client, token).status_code)

    threads = [threading.Thread(target=post) for _ in range(20)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30)
    assert sorted(codes) == [302] + [409] * 19
    assert len(_rows(app)) == 1


def test_a_failed_device_check_cannot_be_replayed(cards, tmp_path):
    app = make(online_spec(device=DEVICE), cards, tmp_path)
    client = app.test_client()
    page(client.get(ENTRY))
    token = page(client.get("/check")).hidden["csrf_token"]
    before = client.get_cookie("session").value
    small = {"csrf_token": token, "width": "800", "height": "600", "video": "played"}
    assert client.post("/check", data=small).headers["Location"].endswith("/screened-out")
    replay = app.test_client()
    replay.set_cookie("session", before)
    fits = {**small, "width": "1280", "height": "800"}
    assert replay.post("/check", data=fits).status_code == 302  # measured, stored in the cookie
    resp = _agree(replay, page(replay.get("/consent")).hidden["csrf_token"])
    assert resp.status_code == 409
    assert [r["state"] for r in _rows(app)] == [db.State.SCREENED_OUT]


@pytest.mark.parametrize("how", ["declined", "withdrawn"])
def test_the_consent_form_is_answered_once(make_app, how):
    app = make_app()
    client = app.test_client()
    token = _consent_form(client)
    if how == "declined":
        client.post("/consent", data={"csrf_token": token, "decision": "decline"})
    else:
        assert _agree(client, token).status_code == 302
        with db.writing(app.extensions["emostudy"].engine) as conn:
            conn.execute(db.participants.update().values(state=db.State.WITHDRAWN))
    assert client.get("/consent").status_code == 409
    assert _agree(client, token).status_code == 409
    assert len(_rows(app)) == 1


def test_consent_needs_the_studys_first_page(make_app):
    """A POST with a cookie that never saw a page of the study (no entry) makes nothing."""
    app = make_app()
    client = app.test_client()
    with client.session_transaction() as s:
        s["csrf"] = "t" * 43
    assert _agree(client, "t" * 43).status_code == 409
    assert _rows(app) == []


def test_a_database_with_repeated_platform_ids_is_refused(cards, tmp_path):
    """A database from before: its participants repeat a platform id. Opening it with this
    version names them instead of serving a study that cannot keep each person once."""
    from emostudy.errors import InputError

    app = make(online_spec(), cards, tmp_path)
    engine = app.extensions["emostudy"].engine
    with db.writing(engine) as conn:
        conn.execute(sa.text("DROP INDEX ux_participants_platform_pid"))
        for n in range(2):
            conn.execute(
                db.participants.insert(),
                {
                    "code": f"P{n}",
                    "token": f"t{n}",
                    "state": db.State.ACTIVE,
                    "language": "en",
                    "created_at": "x",
                    "last_seen_at": "x",
                    "platform_pid": PID,
                },
            )
    engine.dispose()
    with pytest.raises(InputError, match=f"repeat the platform_pid \\['{PID}'\\]"):
        make(online_spec(), cards, tmp_path)
