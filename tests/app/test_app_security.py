"""Login, CSRF, cookies, headers, and who may read which stimulus or data route."""

from __future__ import annotations

import pytest
from apphelpers import complete, consent, page, submit

from study_app.admin import add_user

PASSWORD = "correct horse battery"


@pytest.fixture
def app(make_app, db_url):
    return make_app(db_url)


def _login(app, client, password: str = PASSWORD):
    add_user(app.extensions["emostudy"].engine, "ada", PASSWORD)
    form = page(client.get("/admin/login"))
    return client.post(
        "/admin/login",
        data={"csrf_token": form.hidden["csrf_token"], "name": "ada", "password": password},
    )


def test_every_admin_route_is_denied_without_login(app):
    client = app.test_client()
    routes = [
        r
        for r in app.url_map.iter_rules()
        if r.rule.startswith("/admin") and r.endpoint not in ("admin.login", "admin.logout")
    ]
    assert len(routes) >= 6
    consent(app.test_client())  # there is data to protect
    import sqlalchemy as sa

    from study_app import db

    with app.extensions["emostudy"].engine.connect() as conn:
        code = conn.execute(sa.select(db.participants.c.code)).scalar()
    for rule in routes:
        url = rule.rule.replace("<code>", "Pdeadbeef00")
        for method in rule.methods - {"HEAD", "OPTIONS"}:
            resp = client.open(url, method=method, data={"csrf_token": "x"})
            assert resp.status_code in (302, 400, 401), (url, method, resp.status_code)
            if resp.status_code == 302:
                assert "/admin/login" in resp.headers["Location"]
            assert b"participant_id" not in resp.data and code.encode() not in resp.data


def test_login_dashboard_exports_and_withdraw(app):
    client = app.test_client()
    assert b"there is no default password" in client.get("/admin/login").data
    participant = app.test_client()
    first, acks = complete(participant, n=5)
    assert _login(app, client, "wrong password!").status_code == 401
    assert _login(app, client).status_code == 302
    dash = client.get("/admin/")
    assert dash.status_code == 200 and b"Condition balance" in dash.data
    data = client.get("/admin/participants.json").get_json()
    (p,) = data["participants"]
    assert p["answered"] == 5 and data["responses"] == 5
    raw = client.get("/admin/export/raw.csv")
    assert raw.status_code == 200 and raw.mimetype == "text/csv"
    assert (
        raw.data.count(b"\n") == 6 and b"attachment" in raw.headers["Content-Disposition"].encode()
    )
    assert client.get("/admin/export/wide.csv").status_code == 200
    token = page(dash).hidden["csrf_token"]
    resp = client.post(
        f"/admin/participants/{p['code']}/withdraw",
        data={"csrf_token": token, "reason": "asked to stop"},
    )
    assert resp.status_code == 302
    assert client.get("/admin/participants.json").get_json()["responses"] == 0
    audit = client.get("/admin/audit.json").get_json()["audit"]
    assert audit[-1]["action"] == "withdraw"
    assert audit[-1]["detail"] == {
        "participant": p["code"],
        "responses_removed": 5,
        "previous_state": "active",
        "reason": "asked to stop",
    }
    assert client.get("/admin/export/raw.csv").data.count(b"\n") == 1
    # The withdrawn participant can no longer answer.
    assert "continue" not in page(participant.get("/")).links
    assert b"withdrawn" in participant.get("/trial").data
    resp = submit(participant, first.hidden["csrf_token"], acks[-1]["next"])
    assert resp.status_code == 409
    assert client.get("/admin/participants.json").get_json()["responses"] == 0


def test_login_redirect_stays_on_our_admin_pages(app):
    client = app.test_client()
    add_user(app.extensions["emostudy"].engine, "ada", PASSWORD)
    form = page(client.get("/admin/login"))
    resp = client.post(
        "/admin/login?next=//evil.example/x",
        data={"csrf_token": form.hidden["csrf_token"], "name": "ada", "password": PASSWORD},
    )
    assert resp.headers["Location"] == "/admin/"


def test_passwords_are_hashed_and_short_ones_refused(app):
    import sqlalchemy as sa

    from study_app import db

    engine = app.extensions["emostudy"].engine
    with pytest.raises(ValueError, match="at least 10"):
        add_user(engine, "bob", "short")
    add_user(engine, "bob", PASSWORD)
    with engine.connect() as conn:
        stored = conn.execute(sa.select(db.users.c.password_hash)).scalar()
    assert PASSWORD not in stored and stored.startswith(("scrypt:", "pbkdf2:"))


def test_csrf_is_required_on_every_form(app):
    client = app.test_client()
    client.get("/consent")
    assert client.post("/consent", data={"decision": "agree"}).status_code == 400
    assert (
        client.post("/consent", data={"decision": "agree", "csrf_token": "forged"}).status_code
        == 400
    )
    assert client.post("/admin/login", data={"name": "x", "password": "y"}).status_code == 400


def test_headers_and_cookie_flags(app):
    client = app.test_client()
    first = consent(client)
    resp = client.get("/trial")
    csp = resp.headers["Content-Security-Policy"]
    assert "default-src 'self'" in csp and "script-src 'self'" in csp and "unsafe" not in csp
    assert resp.headers["X-Frame-Options"] == "DENY"
    cookie = client.get_cookie("session")
    assert cookie.http_only and cookie.same_site == "Lax"
    assert len(first.hidden["csrf_token"]) >= 40
    # The cookie is sent again only when the session changes (signing it on every request
    # was a tenth of a submit's work); the session still works.
    ack = submit(client, first.hidden["csrf_token"], first.trial)
    assert ack.status_code == 200 and ack.get_json()["stored"]
    assert "Set-Cookie" not in ack.headers and "Set-Cookie" not in client.get("/trial").headers
    assert client.get_cookie("session").value == cookie.value


def test_stimuli_only_by_opaque_key_and_only_ones_own(app, mm23):
    client = app.test_client()
    trial = consent(client).trial
    src = trial["src"]
    key = src.rsplit("/", 1)[1]
    # The URL names no stimulus, method or emotion.
    assert all(level not in src for level in (*mm23.levels("method"), *mm23.levels("emotion")))
    full = client.get(src)
    assert full.status_code == 200 and full.mimetype in ("video/mp4", "image/png")
    part = client.get(src, headers={"Range": "bytes=0-99"})
    assert part.status_code == 206 and len(part.data) == 100
    assert part.headers["Content-Range"].startswith("bytes 0-99/")
    # A key one character off (never equal to the real one, whatever its last digit).
    off_by_one = key[:-1] + ("1" if key.endswith("0") else "0")
    for bad in (
        "../manifest.json",
        "..%2Fmanifest.json",
        "manifest.json",
        off_by_one,
        "%2e%2e%2f%2e%2e%2fetc%2fpasswd",
        "nova-blendshape-anger-a02-video",
    ):
        assert client.get(f"/stimulus/{bad}").status_code == 404, bad
    # Without a participant cookie, and from the other condition: not served.
    assert app.test_client().get(src).status_code == 404
    store = app.extensions["emostudy"].stimuli
    media = "image" if trial["kind"] == "video" else "video"
    other = store.key(mm23.trials(media)[0].stimulus_id)
    assert client.get(f"/stimulus/{other}").status_code == 404


def test_a_participant_cannot_touch_another_session(app):
    import sqlalchemy as sa

    from study_app import db

    alice, mallory = app.test_client(), app.test_client()
    complete(alice, n=3)
    first = consent(mallory)
    engine = app.extensions["emostudy"].engine
    with engine.connect() as conn:
        alice_code = (
            conn.execute(sa.select(db.participants.c.code).order_by(db.participants.c.id))
            .scalars()
            .first()
        )
    # Mallory's submit can name no participant: the server takes hers from her cookie.
    resp = mallory.post(
        "/trial",
        data={
            "csrf_token": first.hidden["csrf_token"],
            "trial_index": "3",
            "participant_id": alice_code,
            "response_expression": "anger",
            "intensity": "1",
            "appeal": "1",
            "rt_ms": "10",
        },
        headers={"Accept": "application/json"},
    )
    assert resp.status_code == 409
    # A forged cookie is ignored (it is signed).
    forger = app.test_client()
    forger.set_cookie("session", "eyJwdG9rZW4iOiJ4In0.forged.sig")
    assert forger.get("/trial").status_code == 302
    with engine.connect() as conn:
        counts = dict(
            conn.execute(
                sa.select(db.participants.c.code, sa.func.count())
                .join(db.responses)
                .group_by(db.participants.c.code)
            ).all()
        )
    assert counts == {alice_code: 3}
