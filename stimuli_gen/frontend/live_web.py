"""The web side of ``emostudy live``: the preview server (a page, its MJPEG stream and
``/stats.json``) and the browser's camera, whose frames the page posts to ``/frame``.

The page and its script are the files of ``live_page/`` beside this module.
"""

from __future__ import annotations

import html
import io
import json
import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from string import Template
from typing import Any

import numpy as np
from PIL import Image

__all__ = ["FrameError", "BrowserFrames", "LatestFrame", "PreviewServer", "serve", "PAGE_DIR"]

PAGE_DIR = Path(__file__).with_name("live_page")


def _page(name: str) -> Template:
    return Template((PAGE_DIR / name).read_text(encoding="utf-8"))


class FrameError(ValueError):
    """A posted frame that is not a JPEG picture of a sensible size."""


class BrowserFrames:
    """Frames posted by the page's camera: a mailbox of the newest one (a frame that
    arrives while the pipeline is busy replaces the waiting one). Iterating yields frames
    until :meth:`close`, or until none arrived for ``idle_s`` seconds after the first."""

    MAX_BYTES = 4 * 1024 * 1024
    MAX_SIDE = 2048

    def __init__(self, idle_s: float = 10.0):
        import secrets

        self.token = secrets.token_urlsafe(24)  # in the page; a frame must carry it
        self.idle_s = idle_s
        self.cond = threading.Condition()
        self.frame: np.ndarray | None = None
        self.received = 0
        self.closed = False

    @classmethod
    def decode(cls, body: bytes) -> np.ndarray:
        """A posted body as an H × W × 3 picture, or a :class:`FrameError`."""
        if not body.startswith(b"\xff\xd8"):
            raise FrameError("the body is not a JPEG picture")
        try:
            img = Image.open(io.BytesIO(body))
            if max(img.size) > cls.MAX_SIDE or min(img.size) < 16:
                raise FrameError(
                    f"a frame of {img.size[0]}x{img.size[1]} is outside "
                    f"16..{cls.MAX_SIDE} pixels a side"
                )
            return np.asarray(img.convert("RGB"))
        except FrameError:
            raise
        except Exception as exc:  # PIL raises many kinds for a broken file
            raise FrameError(f"the JPEG cannot be decoded: {exc}") from None

    def put(self, frame: np.ndarray, wait_s: float = 0.0) -> None:
        """Leave ``frame`` for the pipeline; with ``wait_s``, return only when the pipeline
        has taken it (or another frame replaced it, or the session ended), waiting at most
        that long."""
        with self.cond:
            self.frame, self.received = frame, self.received + 1
            self.cond.notify_all()
            if wait_s > 0:
                self.cond.wait_for(lambda: self.frame is not frame or self.closed, wait_s)

    def close(self) -> None:
        with self.cond:
            self.closed = True
            self.cond.notify_all()

    def __iter__(self) -> Iterator[np.ndarray]:
        while True:
            with self.cond:
                got = self.cond.wait_for(
                    lambda: self.frame is not None or self.closed,
                    self.idle_s if self.received else None,
                )
                if self.closed or not got:
                    return
                frame, self.frame = self.frame, None
                self.cond.notify_all()  # the poster waits for this
            if frame is not None:  # (it is: closed has returned)
                yield frame


class LatestFrame:
    """The newest preview as JPEG, handed from the pipeline thread to the HTTP threads."""

    def __init__(self):
        self.cond = threading.Condition()
        self.jpeg, self.serial, self.closed = b"", 0, False

    def put(self, image: np.ndarray) -> None:
        buf = io.BytesIO()
        Image.fromarray(image).save(buf, format="JPEG", quality=85)
        with self.cond:
            self.jpeg, self.serial = buf.getvalue(), self.serial + 1
            self.cond.notify_all()

    def wait(self, after: int, timeout: float = 2.0) -> tuple[bytes, int]:
        with self.cond:
            self.cond.wait_for(lambda: self.serial > after or self.closed, timeout)
            return self.jpeg, self.serial

    def close(self) -> None:
        """No more frames: wake every waiting stream so that it ends."""
        with self.cond:
            self.closed = True
            self.cond.notify_all()


class PreviewServer(ThreadingHTTPServer):
    """The preview's HTTP server and what it serves: the newest frame, the numbers, the
    names on the page, and the browser's camera if there is one."""

    daemon_threads = True

    def __init__(
        self,
        address: tuple[str, int],
        latest: LatestFrame,
        stats: Any,
        character: str,
        method: str,
        camera: BrowserFrames | None = None,
    ):
        self.latest, self.stats, self.camera = latest, stats, camera
        self.character, self.method = character, method
        super().__init__(address, _Handler)


class _Handler(BaseHTTPRequestHandler):
    """The preview's requests; what it serves is its server's (a :class:`PreviewServer`)."""

    server: PreviewServer

    timeout = 5.0  # a stalled client cannot hold a thread

    def log_message(self, *args) -> None:  # quiet: the terminal shows progress
        pass

    def do_POST(self) -> None:
        """A camera frame: this page's token, a JPEG body of a bounded size."""
        import hmac

        camera = self.server.camera
        if self.path != "/frame" or camera is None:
            self._send(b"not found\n", "text/plain", 404)
            return
        if not hmac.compare_digest(self.headers.get("X-Live-Token", ""), camera.token):
            self._send(b"frames come from this server's page (X-Live-Token)\n", "text/plain", 403)
            return
        length = self.headers.get("Content-Length", "")
        if not length.isascii() or not length.isdigit():
            self._send(b"a frame needs a Content-Length\n", "text/plain", 411)
            return
        if int(length) > camera.MAX_BYTES:
            self.close_connection = True
            self._send(b"a frame is at most 4 MiB\n", "text/plain", 413)
            return
        if camera.closed:
            self._send(b"the session has ended\n", "text/plain", 410)
            return
        try:
            body = self.rfile.read(int(length))
        except TimeoutError:  # promised a body, did not send it
            self.close_connection = True
            self._send(b"the frame did not arrive in time\n", "text/plain", 408)
            return
        try:
            frame = camera.decode(body)
        except FrameError as exc:
            self._send(f"{exc}\n".encode(), "text/plain", 400)
            return
        # Answered when the pipeline takes the frame: the page sends its next one
        # then, so it captures and encodes no more frames than are shown. Answered at
        # once, the page sent 38 frames/s and the pipeline, sharing the cores with the
        # browser and those uploads, showed 9 (docs/frontend.md).
        camera.put(frame, wait_s=self.timeout / 2)
        self._send(b"ok\n", "text/plain")

    def _send(self, body: bytes, kind: str, code: int = 200) -> None:
        self.send_response(code)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def do_GET(self) -> None:
        srv = self.server
        camera, latest = srv.camera, srv.latest
        if self.path == "/":
            cam = _page("camera.html").substitute(token=camera.token) if camera is not None else ""
            page = _page("index.html").substitute(
                character=html.escape(srv.character), method=html.escape(srv.method), camera=cam
            )
            self._send(page.encode(), "text/html; charset=utf-8")
        elif self.path == "/camera.js" and camera is not None:
            self._send((PAGE_DIR / "camera.js").read_bytes(), "text/javascript; charset=utf-8")
        elif self.path == "/stats.json":
            self._send(json.dumps(srv.stats.to_dict()).encode(), "application/json")
        elif self.path == "/frame.jpg":
            jpeg, _ = latest.wait(0)
            if not jpeg:
                self._send(b"no frame yet\n", "text/plain", 503)
            else:
                self._send(jpeg, "image/jpeg")
        elif self.path == "/stream.mjpg":
            self.send_response(200)
            self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            serial = 0
            try:
                while True:
                    jpeg, new = latest.wait(serial)
                    if new == serial:  # closed, or no frame for a while
                        if latest.closed:
                            break
                        continue
                    serial = new
                    self.wfile.write(
                        b"--frame\r\nContent-Type: image/jpeg\r\n"
                        + f"Content-Length: {len(jpeg)}\r\n\r\n".encode()
                        + jpeg
                        + b"\r\n"
                    )
            except (BrokenPipeError, ConnectionResetError):
                pass
        else:
            self._send(f"{self.path}: not found\n".encode(), "text/plain", 404)


def serve(
    latest: LatestFrame,
    stats: Any,
    port: int,
    character: str,
    method: str,
    host: str = "127.0.0.1",
    camera: BrowserFrames | None = None,
) -> PreviewServer:
    """Start the preview server in a thread; returns it (``shutdown()`` stops it). With a
    ``camera``, the page also captures the browser's webcam and posts its frames there.
    ``stats`` is the run's :class:`~stimuli_gen.frontend.live.LiveStats`."""
    server = PreviewServer((host, port), latest, stats, character, method, camera)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server
