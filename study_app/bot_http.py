"""The bots' browser: HTTP/1.1 with keep-alive, cookies, redirects and patient retries
(:class:`Client`), the study's address checked (:func:`check_url`), and the page read as a
participant's browser reads it (:class:`Page`: its links, hidden fields and trial)."""

from __future__ import annotations

import http.client
import json
import ssl
import time
import urllib.parse
from html.parser import HTMLParser
from typing import Any

from emostudy.errors import UsageError

__all__ = ["BotError", "Page", "Client", "check_url", "link", "hidden"]


class BotError(RuntimeError):
    """The app answered something a participant's browser could not continue from."""


class Page(HTMLParser):
    """The parts of a page a bot acts on: links by id, form fields, the trial's JSON."""

    def __init__(self, html: str):
        super().__init__()
        self.links: dict[str, str] = {}
        self.hidden: dict[str, str] = {}
        self.options: dict[str, list[str]] = {}
        self.trial: dict | None = None
        self.ids: dict[str, str] = {}
        self._in: str | None = None
        self._text: list[str] = []
        self.feed(html)

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "a" and a.get("id") and a.get("href"):
            self.links[a["id"]] = a["href"]
        if tag == "input":
            if a.get("type") == "hidden" and a.get("name"):
                self.hidden.setdefault(a["name"], a.get("value") or "")
            elif a.get("type") == "radio":
                self.options.setdefault(a["name"], []).append(a["value"])
        if a.get("id") in ("trial-data", "completion-code"):
            self._in, self._text = a["id"], []

    def handle_data(self, data):
        if self._in:
            self._text.append(data)

    def handle_endtag(self, tag):
        if self._in and tag in ("script", "p"):
            text = "".join(self._text).strip()
            if self._in == "trial-data":
                self.trial = json.loads(text)
            else:
                self.ids[self._in] = text
            self._in = None


def link(page: Page, name: str, where: str) -> str:
    if name not in page.links:
        raise BotError(f"{where}: no '{name}' link (is this the study's address?)")
    return page.links[name]


def hidden(page: Page, name: str) -> str:
    if name not in page.hidden:
        raise BotError(f"the page has no '{name}' field (is this the study's address?)")
    return page.hidden[name]


def check_url(url: str) -> urllib.parse.SplitResult:
    """The study's address: ``http://`` or ``https://`` and a host, else a ValueError."""
    u = urllib.parse.urlsplit(url)
    try:
        _ = u.port  # a non-numeric port raises here
    except ValueError:
        raise UsageError(f"--url {url}: the port must be a number") from None
    if u.scheme not in ("http", "https") or not u.hostname:
        raise UsageError(f"--url {url}: give http://HOST:PORT or https://HOST[:PORT]")
    return u


class Client:
    """One browser's HTTP: a keep-alive connection, cookies, redirects, patient retries."""

    def __init__(self, base: str, timeout: float, patience: float, cafile: str | None = None):
        u = check_url(base)
        self.tls = u.scheme == "https"
        self.host, self.port = str(u.hostname), u.port or (443 if self.tls else 80)  # checked
        # https: the system's trusted certificates, and ``cafile`` (a study's own CA).
        self.context = ssl.create_default_context() if self.tls else None
        if self.context is not None and cafile:
            self.context.load_verify_locations(cafile)
        self.timeout, self.patience = timeout, patience
        self.cookies: dict[str, str] = {}
        self.conn: http.client.HTTPConnection | None = None
        self.retries = 0

    def _once(self, method: str, path: str, body: bytes | None, headers: dict) -> tuple:
        if self.conn is None:
            self.conn = (
                http.client.HTTPSConnection(
                    self.host, self.port, timeout=self.timeout, context=self.context
                )
                if self.tls
                else http.client.HTTPConnection(self.host, self.port, timeout=self.timeout)
            )
        h = {"User-Agent": "emostudy-bot", **headers}
        if self.cookies:
            h["Cookie"] = "; ".join(f"{k}={v}" for k, v in self.cookies.items())
        self.conn.request(method, path, body=body, headers=h)
        resp = self.conn.getresponse()
        data = resp.read()
        for value in resp.headers.get_all("Set-Cookie") or []:
            name, _, rest = value.partition("=")
            self.cookies[name.strip()] = rest.split(";", 1)[0]
        if resp.headers.get("Connection", "").lower() == "close":
            self.close()
        return resp.status, resp.headers, data

    def request(
        self, method: str, path: str, form: dict | None = None, headers: dict | None = None
    ) -> tuple[int, Any, bytes]:
        """Send, resending the same request while the server is unreachable or 5xx."""
        body = urllib.parse.urlencode(form).encode() if form is not None else None
        hdrs = dict(headers or {})
        if body is not None:
            hdrs["Content-Type"] = "application/x-www-form-urlencoded"
        deadline = time.monotonic() + self.patience
        delay = 0.1
        last = ""
        while True:
            try:
                status, resp_headers, data = self._once(method, path, body, hdrs)
                if status < 500:
                    break
                last = f"HTTP {status}"
            except ssl.SSLCertVerificationError as exc:
                # Not a server that is down: waiting will not make its certificate trusted.
                self.close()
                raise BotError(
                    f"{method} {path}: the server's certificate is not trusted "
                    f"({exc.verify_message}); give --cafile"
                ) from None
            except (OSError, http.client.HTTPException) as exc:
                self.close()
                last = type(exc).__name__
            if time.monotonic() > deadline:
                raise BotError(
                    f"{method} {path}: no answer for {self.patience:.0f} s (last: {last})"
                )
            self.retries += 1
            time.sleep(delay)
            delay = min(delay * 2, 1.0)
        if status in (301, 302, 303, 307) and resp_headers.get("Location"):
            loc = urllib.parse.urlsplit(resp_headers["Location"])
            if loc.netloc and loc.hostname != self.host:
                return status, resp_headers, data  # off to another site (a platform)
            target = loc.path + (f"?{loc.query}" if loc.query else "")
            return self.request("GET", target)
        return status, resp_headers, data

    def page(self, path: str) -> Page:
        status, _, data = self.request("GET", path)
        if status != 200:
            raise BotError(f"GET {path}: HTTP {status}: {data[:200]!r}")
        return Page(data.decode("utf-8"))

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()
            self.conn = None
