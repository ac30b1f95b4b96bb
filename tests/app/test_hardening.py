"""The rows of the outside probe (issue 16) that are fixed, one test per row; each failed
before its fix."""

from __future__ import annotations

import csv
import io

import pytest
from apphelpers import consent, page, self_signed_certificate, submit

from study_app.export import raw_csv, wide_csv


@pytest.fixture
def app(make_app):
    return make_app()


def _first(app):
    client = app.test_client()
    first = consent(client)
    return client, first.hidden["csrf_token"], first.trial


@pytest.mark.parametrize(
    "field, value",
    [
        ("trial_index", "²"),  # str.isdigit() is True, int() raises: was a 500
        ("trial_index", "9" * 5000),  # int() of 5,000 digits: was a 500
        ("trial_index", "٣"),  # Arabic-Indic three
        ("intensity", "٣"),  # was stored as 3
        ("appeal", "５"),  # full-width five
        ("rt_ms", "١٢٣٤"),  # float() reads other scripts' digits too
        ("rt_ms", "nan"),
        ("rt_ms", "1e9999"),
    ],
)
def test_numbers_are_ascii_digits_within_bounds(app, field, value):
    client, token, trial = _first(app)
    form = {
        "csrf_token": token,
        "trial_index": trial["index"],
        "response_expression": "anger",
        "intensity": 5,
        "appeal": 4,
        "rt_ms": 1234.5,
        field: value,
    }
    resp = client.post("/trial", data=form, headers={"Accept": "application/json"})
    assert resp.status_code == 400, (field, value, resp.status_code)
    assert field in resp.get_data(as_text=True)
    assert (
        raw_csv(app.extensions["emostudy"].engine, app.extensions["emostudy"].protocol).count("\n")
        == 1
    )  # the header only: nothing was stored


@pytest.mark.parametrize(
    "events", ['=HYPERLINK("http://x.test","click")', "+1+1", "-2+3", "@SUM(A1)", "\tcmd", "\rcmd"]
)
def test_csv_exports_neutralise_formulas(app, events):
    client, token, trial = _first(app)
    assert submit(client, token, trial, playback_events=events).status_code == 200
    state = app.extensions["emostudy"]
    for text in (raw_csv(state.engine, state.protocol), wide_csv(state.engine, state.protocol)):
        for row in csv.reader(io.StringIO(text)):
            for cell in row:
                assert not cell.startswith(("=", "+", "@", "\t", "\r")), cell
                assert not (cell.startswith("-") and not cell[1:2].isdigit()), cell
    rows = list(csv.DictReader(io.StringIO(raw_csv(state.engine, state.protocol))))
    assert rows[0]["playback_events"] == "'" + events.replace("\r", "\n")  # CR: quoted LF


def test_a_missing_stimulus_folder_is_named_once(tmp_path, mm23):
    from study_app.stimuli import StimulusStore

    store = StimulusStore.open(tmp_path / "no-such-folder", mm23, b"k" * 32)
    assert not store.ready
    assert "{folder}" not in store.problem and store.problem.count("stimuli build") == 1
    assert f"--out {tmp_path / 'no-such-folder'}" in store.problem


def _tls_server(tmp_path):
    """A TLS server on 127.0.0.1 with a certificate made here, that serves a page that is
    not the study's; (server, its CA file). Skips where openssl is missing."""
    import shutil
    import ssl
    import threading
    from http.server import BaseHTTPRequestHandler, HTTPServer

    if shutil.which("openssl") is None:
        pytest.skip("openssl is not installed")
    key, cert = self_signed_certificate(tmp_path)

    class Handler(BaseHTTPRequestHandler):
        def log_message(self, *args) -> None:
            pass

        def do_GET(self) -> None:
            body = b"<html><body>not a study</body></html>"
            self.send_response(200)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

    server = HTTPServer(("127.0.0.1", 0), Handler)
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    ctx.load_cert_chain(cert, key)
    server.socket = ctx.wrap_socket(server.socket, server_side=True)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server, cert


def test_bots_speak_https_and_bad_urls_are_usage_errors(tmp_path, capsys):
    from emostudy.cli import main
    from study_app.bots import Bot, RandomPolicy

    for url in ("ftp://127.0.0.1/", "http://", "https://127.0.0.1:port/"):
        assert main(["bots", "--url", url, "--n", "1"]) == 2
        err = capsys.readouterr().err
        assert err.startswith("emostudy bots: error: --url") and "Traceback" not in err
    server, cert = _tls_server(tmp_path)
    url = f"https://127.0.0.1:{server.server_address[1]}"
    try:
        # Trusting the study's certificate, the bot talks TLS and reads the page (which is
        # not a study's, so it stops there); without it, the handshake is refused.
        res = Bot(url, RandomPolicy(), 1, cafile=str(cert), patience=1.0).run()
        assert res.error and "certificate" not in res.error.lower()
        res = Bot(url, RandomPolicy(), 1, patience=1.0).run()
        assert res.error and "certificate" in res.error.lower()
    finally:
        server.shutdown()


def test_export_refuses_what_is_not_a_regular_file(app, tmp_path, capsys):
    """`export --out` a folder, a symbolic link, a pipe or a path it cannot make: a one-line
    error and exit 2, the link and its target untouched; a file that is not a database
    too."""
    import os

    from conftest import PROTOCOL

    from emostudy.cli import main

    client, token, trial = _first(app)
    assert submit(client, token, trial).status_code == 200
    url = str(app.extensions["emostudy"].engine.url)
    target = tmp_path / "kept.txt"
    target.write_text("keep me\n")
    link = tmp_path / "link.csv"
    link.symlink_to(target)
    pipe = tmp_path / "pipe.csv"
    os.mkfifo(pipe)
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    cases = {
        tmp_path: "is a folder",
        link: "is a symbolic link",
        pipe: "not a regular file",
        blocker / "raw.csv": "cannot write",
    }
    for out, message in cases.items():
        assert (
            main(["export", "--database", url, "--protocol", str(PROTOCOL), "--out", str(out)]) == 2
        ), out
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err and len(err.splitlines()) == 1
    assert link.is_symlink() and target.read_text() == "keep me\n"
    not_db = tmp_path / "notes.sqlite"
    not_db.write_text("these are my notes, not a database\n" * 20)
    assert (
        main(["export", "--database", f"sqlite:///{not_db}", "--out", str(tmp_path / "x.csv")]) == 2
    )
    assert "cannot open database" in capsys.readouterr().err
    assert (
        main(
            [
                "export",
                "--database",
                url,
                "--protocol",
                str(PROTOCOL),
                "--out",
                str(tmp_path / "ok.csv"),
            ]
        )
        == 0
    )
    assert (tmp_path / "ok.csv").read_text().count("\n") == 2


PASSWORD = "correct horse battery"


def _login(app, client, name: str = "ada", password: str = PASSWORD):
    from apphelpers import page

    form = page(client.get("/admin/login"))
    return client.post(
        "/admin/login",
        data={"csrf_token": form.hidden["csrf_token"], "name": name, "password": password},
    )


def _cookie(client) -> str:
    return client.get_cookie("session").value


def test_logout_and_a_password_reset_end_every_session(app):
    """Row 1: a cookie saved before logout (or before a password reset) was accepted on
    every admin route for 7 days."""
    from study_app.admin import add_user

    engine = app.extensions["emostudy"].engine
    add_user(engine, "ada", PASSWORD)
    laptop, other = app.test_client(), app.test_client()
    assert _login(app, laptop).status_code == 302 and _login(app, other).status_code == 302
    saved = _cookie(laptop)
    assert laptop.get("/admin/participants.json").status_code == 200
    token = laptop.get("/admin/").data.split(b'name="csrf_token" value="')[1].split(b'"')[0]
    assert laptop.post("/admin/logout", data={"csrf_token": token.decode()}).status_code == 302
    thief = app.test_client()
    thief.set_cookie("session", saved)
    assert thief.get("/admin/participants.json").status_code == 401  # the replay
    assert other.get("/admin/participants.json").status_code == 401  # every session
    assert _login(app, other).status_code == 302
    saved = _cookie(other)
    add_user(engine, "ada", "a new long password")  # the reset
    thief.set_cookie("session", saved)
    assert thief.get("/admin/participants.json").status_code == 401
    assert other.get("/admin/export/raw.csv").status_code == 401
    assert _login(app, other, password="a new long password").status_code == 302
    assert other.get("/admin/participants.json").status_code == 200


def test_logins_are_throttled_per_account_and_address(app, monkeypatch):
    """Row 2: 40 wrong passwords in a row were all answered at once (130 ms of scrypt each).
    After 5 failures an account is refused with 429 and Retry-After, before the password
    hash is checked; its owner gets in again once the delay has passed."""
    import study_app.admin as admin
    from study_app.admin import add_user

    add_user(app.extensions["emostudy"].engine, "ada", PASSWORD)
    checked = []
    real = admin.check_password_hash
    monkeypatch.setattr(
        admin, "check_password_hash", lambda h, pw: checked.append(pw) or real(h, pw)
    )
    clock = [1_000_000.0]
    monkeypatch.setattr("time.time", lambda: clock[0])
    client = app.test_client()
    codes = [_login(app, client, password=f"wrong {k}").status_code for k in range(8)]
    assert codes == [401] * 5 + [401] + [429, 429]
    assert len(checked) == 6  # the refused ones never reach the hash
    resp = _login(app, client)  # even the right password, for now
    assert resp.status_code == 429 and 1 <= int(resp.headers["Retry-After"]) <= 30
    # Another browser may not try the same account either.
    other = app.test_client()
    assert _login(app, other).status_code == 429
    clock[0] += 31  # the delay has passed
    assert _login(app, client).status_code == 302
    assert _login(app, client, password="wrong again").status_code == 401  # count cleared


def test_parallel_wrong_logins_get_no_more_checks(app, monkeypatch):
    """Issue 47: 30 wrong logins at once had 9 passwords checked instead of 6 (the lock's
    check and the failure's record were two transactions). The attempt now counts in the
    transaction that lets it through."""
    import threading

    import study_app.admin as admin
    from study_app.admin import FREE_FAILURES, add_user

    add_user(app.extensions["emostudy"].engine, "ada", PASSWORD)
    checked, lock = [], threading.Lock()
    real = admin.check_password_hash

    def counted(h, pw):
        with lock:
            checked.append(pw)
        return real(h, pw)

    monkeypatch.setattr(admin, "check_password_hash", counted)
    forms = []
    for _ in range(30):
        client = app.test_client()
        forms.append((client, page(client.get("/admin/login")).hidden["csrf_token"]))
    barrier, codes = threading.Barrier(30), []

    def attempt(client, token):
        barrier.wait(timeout=10)
        data = {"csrf_token": token, "name": "ada", "password": "wrong"}
        codes.append(client.post("/admin/login", data=data).status_code)

    threads = [threading.Thread(target=attempt, args=f) for f in forms]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert len(codes) == 30 and len(checked) <= FREE_FAILURES + 1
    assert codes.count(429) >= 30 - FREE_FAILURES - 1


def test_an_unknown_name_costs_a_password_check_too(app, monkeypatch):
    """Issue 47: a login took 110 ms for an existing name and 5 ms for an unknown one, which
    told which names exist."""
    import study_app.admin as admin
    from study_app.admin import add_user

    add_user(app.extensions["emostudy"].engine, "ada", PASSWORD)
    checked = []
    real = admin.check_password_hash
    monkeypatch.setattr(
        admin, "check_password_hash", lambda h, pw: checked.append(h) or real(h, pw)
    )
    assert _login(app, app.test_client(), name="nobody", password="x").status_code == 401
    assert _login(app, app.test_client(), name="ada", password="x").status_code == 401
    assert len(checked) == 2 and checked[0].split("$")[0] == checked[1].split("$")[0]


@pytest.mark.parametrize(
    "next_", ["/admin/%0d%0aSet-Cookie:%20x=1", "//evil.example/admin/", "/admin/\\evil"]
)
def test_the_login_redirect_stays_on_our_admin_pages(app, next_):
    """A CR/LF in ``next=`` was a 500; another host was never allowed."""
    from study_app.admin import add_user

    add_user(app.extensions["emostudy"].engine, "ada", PASSWORD)
    client = app.test_client()
    form = page(client.get("/admin/login"))
    resp = client.post(
        f"/admin/login?next={next_}",
        data={"csrf_token": form.hidden["csrf_token"], "name": "ada", "password": PASSWORD},
    )
    assert resp.status_code == 302 and resp.headers["Location"] == "/admin/"


@pytest.mark.parametrize("path", ["/admin//login", "/admin"])
def test_routing_redirects_do_not_name_a_forged_host(app, path):
    """Issue 47: ``/admin//login`` with ``Host: evil.example`` was redirected there."""
    resp = app.test_client().get(path, headers={"Host": "evil.example"})
    assert resp.status_code == 308
    assert resp.headers["Location"].startswith("/admin/") and "evil" not in resp.headers["Location"]


def test_one_address_guessing_many_accounts_is_throttled(app):
    client = app.test_client()
    codes = [_login(app, client, name=f"user{k}", password="x" * 12).status_code for k in range(7)]
    assert codes[:6] == [401] * 6 and codes[6] == 429


def test_a_stimulus_changed_while_serving_is_not_served(make_app):
    """Row 6: a file changed under the running server was still served, with the old
    sha256 as its ETag, and /healthz stayed green. Issue 47: with two workers only the one
    that found it paused (3 of 8 newcomers still consented), and /healthz named the
    server's paths. ``other`` is a second worker: another app on the same database."""
    import os

    from study_app.admin import overview

    app, other = make_app(), make_app()
    client = app.test_client()
    first = consent(client)
    src = first.trial["src"]
    ok = client.get(src)
    assert ok.status_code == 200 and client.get("/healthz").status_code == 200
    store = app.extensions["emostudy"].stimuli
    entry = store.by_key(src.rsplit("/", 1)[-1])
    path = store.folder / entry.path
    original = path.read_bytes()
    try:
        path.write_bytes(original[:-1] + bytes([original[-1] ^ 1]))  # one bit
        os.utime(path, ns=(1, 1))
        assert client.get(src).status_code == 503
        health = client.get("/healthz")
        assert health.status_code == 503 and not health.get_json()["ok"]
        problem = health.get_json()["problem"]
        assert "changed" in problem and str(store.folder) not in problem
        assert entry.path.split("/")[-1] not in problem  # names tell method and emotion
        with app.test_request_context():
            assert entry.path in overview()["stimuli_problem"]  # the experimenter's page
        newcomer = other.test_client()
        assert newcomer.get("/healthz").status_code == 503
        assert newcomer.get("/consent").status_code == 503  # no worker starts sessions
        path.write_bytes(original)  # put back: still not served by this
        assert client.get(src).status_code == 503  # process (restart after a rebuild)
    finally:
        path.write_bytes(original)
        store.changed.clear()
    # A file only touched (same bytes) is served on.
    os.utime(path, ns=(2, 2))
    assert client.get(src).status_code == 200


# A request that is not whole by then gets 408 (study_app.gthread_guard.REQUEST_SECONDS).
_ANSWERED_WITHIN = 10.0 + 3.0
_ATTACKS = {
    # half a body, then nothing (issue 16, row 9; issue 47: 8-12 of them froze /healthz)
    "partial uploads": (
        20,
        b"POST /trial HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 1000\r\n"
        b"Content-Type: application/x-www-form-urlencoded\r\n\r\ntrial_index=1",
        b"HTTP/1.1 408",
    ),
    # a chunked body sent slowly: 4 froze every worker (issue 47)
    "chunked uploads": (
        8,
        b"POST /trial HTTP/1.1\r\nHost: 127.0.0.1\r\nTransfer-Encoding: chunked\r\n"
        b"Content-Type: application/x-www-form-urlencoded\r\n\r\n5\r\ntrial\r\n",
        b"HTTP/1.1 411",
    ),
    # headers that never end: 40 froze every worker (issue 47)
    "slow headers": (60, b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: a", b"HTTP/1.1 408"),
}


@pytest.mark.slow
@pytest.mark.parametrize("attack", list(_ATTACKS))
def test_slow_clients_do_not_stall_the_server(tmp_path, cards, attack):
    """Connections that send a request slowly, or half of one, hold no server thread:
    /healthz answers at once while they wait, and each gets its 408 (or 411) in time.
    Only 127.0.0.1; bounded in count and time."""
    import socket
    import time
    import urllib.request

    from conftest import PROTOCOL

    from study_app.server import ServerProcess

    count, sent, answer = _ATTACKS[attack]
    with ServerProcess(
        ["--protocol", str(PROTOCOL), "--stimuli", str(cards)],
        instance=tmp_path / "instance",
        log=tmp_path / "server.log",
    ) as srv:
        host, port = "127.0.0.1", int(srv.url.rsplit(":", 1)[1])
        started = time.monotonic()
        stalled = []
        for _ in range(count):
            s = socket.create_connection((host, port), timeout=_ANSWERED_WITHIN)
            s.sendall(sent)
            stalled.append(s)
        time.sleep(0.5)  # they are all in the server now
        while time.monotonic() - started < 7.0:  # while they wait (and past 5 s, when
            # the body deadline of the app answered them, and gunicorn lingered on each)
            t0 = time.monotonic()
            with urllib.request.urlopen(srv.url + "/healthz", timeout=5) as resp:
                assert resp.status == 200
            assert time.monotonic() - t0 < 1.0
            time.sleep(0.3)
        for s in stalled:
            got = s.recv(200)
            assert got.startswith(answer), got
            s.close()
        assert time.monotonic() - started < _ANSWERED_WITHIN
