"""CSRF tokens, security headers and the experimenter login check."""

from __future__ import annotations

import functools
import hmac
import secrets
from collections.abc import Callable

from flask import Flask, abort, g, redirect, request, session, url_for

__all__ = ["csrf_token", "install", "login_required", "CSP", "csp", "BodyDeadline", "BODY_SECONDS"]

CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self'; "
    "media-src 'self'; connect-src 'self'; object-src 'none'; base-uri 'none'; "
    "frame-ancestors 'none'; form-action 'self'"
)


def csrf_token() -> str:
    """The session's CSRF token (made on first use); every form carries it."""
    if "csrf" not in session:
        session["csrf"] = secrets.token_urlsafe(32)
    return session["csrf"]


def _check_csrf() -> None:
    if request.method not in ("POST", "PUT", "PATCH", "DELETE"):
        return
    sent = request.form.get("csrf_token") or request.headers.get("X-CSRF-Token") or ""
    if not session.get("csrf") or not hmac.compare_digest(sent, session["csrf"]):
        abort(
            400,
            description="the form's security token is missing or expired; reload "
            "the page and try again",
        )


def csp(form_targets: tuple[str, ...] = ()) -> str:
    """The policy, with ``form_targets`` (origins) allowed as where a form may end up: a
    form posted here may be redirected to the recruitment platform (declining consent, the
    device check), and browsers apply ``form-action`` to the redirect's target too."""
    return CSP + "".join(f" {origin}" for origin in form_targets)


def _headers(resp):
    from flask import current_app

    resp.headers["Content-Security-Policy"] = current_app.config["EMOSTUDY_CSP"]
    resp.headers["X-Content-Type-Options"] = "nosniff"
    resp.headers["Referrer-Policy"] = "no-referrer"
    resp.headers["X-Frame-Options"] = "DENY"
    if "Cache-Control" not in resp.headers:
        resp.headers["Cache-Control"] = "no-store"
    return resp


def install(app: Flask, form_targets: tuple[str, ...] = ()) -> None:
    app.config.update(
        SESSION_COOKIE_HTTPONLY=True, SESSION_COOKIE_SAMESITE="Lax", EMOSTUDY_CSP=csp(form_targets)
    )
    app.before_request(_check_csrf)
    app.after_request(_headers)
    app.after_request(_relative_redirect)
    app.jinja_env.globals["csrf_token"] = csrf_token


def _relative_redirect(resp):
    """Werkzeug's routing redirects (``/admin`` → ``/admin/``, ``//`` merged) name the host
    the request's Host header gave, which a client can forge: they go out as paths, which
    the browser resolves against the address it asked."""
    from urllib.parse import urlsplit, urlunsplit

    location = resp.headers.get("Location")
    if location and 300 <= resp.status_code < 400:
        url = urlsplit(location)
        if url.netloc and url.netloc == request.host:
            resp.headers["Location"] = urlunsplit(("", "", url.path or "/", url.query, ""))
    return resp


def login_required(view: Callable) -> Callable:
    """Experimenter pages: redirect to the login page; data routes (CSV, JSON) answer 401."""

    @functools.wraps(view)
    def wrapped(*args, **kwargs):
        if g.get("user") is None:
            if request.path.endswith((".csv", ".json")) or request.method != "GET":
                abort(401)
            return redirect(url_for("admin.login", next=request.path))
        return view(*args, **kwargs)

    return wrapped


BODY_SECONDS = 5.0  # a request body must arrive within this long


class ExecutionSlots:
    """WSGI middleware: at most ``slots`` requests of this process run the app at once; the
    others wait on a semaphore, holding their server thread but not the interpreter.

    Python runs one thread at a time. With 16 requests running, the one that holds the
    database's write lock, back from its fsync, waits for the interpreter behind the other
    15 (5 ms each at most, CPython's switch interval), and every submit queues behind it:
    under 100 participants the submit p99 inside the server was 57-71 ms, of requests
    that take 2-3 ms alone. Two slots made it 34-46 ms in one worker, and 16-23 ms with a
    worker per core (docs/benchmarks.md). Slow clients do not take a slot:
    :class:`BodyDeadline`, outside, has read the body first.
    """

    def __init__(self, app, slots: int = 2):
        import threading

        self.app, self.slots = app, threading.BoundedSemaphore(max(1, slots))

    def __call__(self, environ, start_response):
        with self.slots:
            return self.app(environ, start_response)


class BodyDeadline:
    """WSGI middleware: read a request's body whole, within ``seconds``, before the app sees
    it; a client that sends half a body and waits gets 408 and its connection is closed,
    instead of holding a server thread for as long as it likes (slowloris).

    It needs the connection's socket, which gunicorn gives as ``gunicorn.socket``; under
    another server (the test client, waitress, which buffers bodies itself) it only reads.
    """

    def __init__(self, app, seconds: float = BODY_SECONDS, max_bytes: int = 64 * 1024):
        self.app, self.seconds, self.max_bytes = app, seconds, max_bytes

    def __call__(self, environ, start_response):
        import io
        import time

        if environ.get("HTTP_TRANSFER_ENCODING"):
            # A chunked body has no length to read against the deadline, and the app would
            # read it in a server thread at the client's pace. Browsers send lengths.
            start_response(
                "411 Length Required", [("Content-Type", "text/plain"), ("Connection", "close")]
            )
            return [b"send the request body with a Content-Length\n"]
        try:
            length = int(environ.get("CONTENT_LENGTH") or 0)
        except ValueError:
            length = 0
        if length <= 0 or length > self.max_bytes:  # too large: the app answers 413
            return self.app(environ, start_response)
        sock = environ.get("gunicorn.socket")
        deadline = time.monotonic() + self.seconds
        stream, chunks, got = environ["wsgi.input"], [], 0
        try:
            while got < length:
                if sock is not None:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        raise TimeoutError
                    sock.settimeout(left)
                chunk = stream.read(min(65536, length - got))
                if not chunk:
                    break
                chunks.append(chunk)
                got += len(chunk)
        except (TimeoutError, OSError):
            start_response(
                "408 Request Timeout", [("Content-Type", "text/plain"), ("Connection", "close")]
            )
            return [b"the request body did not arrive in time\n"]
        finally:
            if sock is not None:
                sock.settimeout(None)
        environ["wsgi.input"] = io.BytesIO(b"".join(chunks))
        environ["CONTENT_LENGTH"] = str(got)
        return self.app(environ, start_response)
