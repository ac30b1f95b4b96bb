"""gunicorn's threaded worker, made to hold against clients that send slowly.

``emostudy serve`` runs bare in labs, with no proxy in front to buffer requests. gunicorn's
gthread worker gives a connection to a thread as soon as its first byte arrives, and the
thread then waits for the rest at the client's pace: 40 connections sending their headers a
byte at a time held every thread, and a few partial uploads did too (issue 47). Here the
worker's main loop, which polls every connection without blocking, gathers a request's
head and its body (a ``Content-Length`` of at most :data:`BUFFERED_BODY`) first, and hands
the connection to a thread only when they are whole; a request that is not whole within
:data:`REQUEST_SECONDS` is answered 408 and closed. And a lingering close (gunicorn waits
up to 2 s for the client to finish sending, RFC 9112 §9.6) runs in a closer thread, not in
that main loop, which each one froze.

TLS connections (``cfg.is_ssl``) are passed through as gthread has them: their bytes are not
readable before the handshake, which runs in a thread.
"""

from __future__ import annotations

import contextlib
import re
import socket
import time
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from selectors import EVENT_READ
from typing import Any

from gunicorn.workers.gthread import ThreadWorker

__all__ = ["GuardedThreadWorker", "REQUEST_SECONDS", "BUFFERED_BODY"]

REQUEST_SECONDS = 10.0  # a request's head and body, from its first byte
BUFFERED_BODY = 64 * 1024  # the app's largest body (a form); larger ones are refused (413)
_HEAD_LIMIT = 64 * 1024  # gunicorn refuses heads over its field limits itself
_LENGTH = re.compile(rb"\r\ncontent-length:[ \t]*([0-9]{1,12})[ \t]*\r\n", re.IGNORECASE)
_TIMEOUT = b"HTTP/1.1 408 Request Timeout\r\nConnection: close\r\nContent-Length: 0\r\n\r\n"


def _whole(data: bytes) -> bool:
    """Whether ``data`` holds a request's head and all of a body the worker buffers."""
    end = data.find(b"\r\n\r\n")
    if end < 0:
        return len(data) >= _HEAD_LIMIT
    head = data[: end + 2].lower()
    if b"\r\ntransfer-encoding:" in head:
        return True  # refused at once by the app (411)
    m = _LENGTH.search(head)
    length = int(m.group(1)) if m else 0
    return length > BUFFERED_BODY or len(data) >= end + 4 + length


class GuardedThreadWorker(ThreadWorker):
    """gthread with requests gathered in the main loop before a thread takes them (see the
    module's docstring)."""

    def init_process(self) -> None:
        self._gathering: dict[Any, tuple[float, bytearray]] = {}  # TConn → (deadline, bytes)
        self._closer = ThreadPoolExecutor(max_workers=4, thread_name_prefix="linger")
        super().init_process()

    def enqueue_req(self, conn) -> None:
        if self.cfg.is_ssl:
            super().enqueue_req(conn)
            return
        if conn.parser is not None and conn.parser.unreader.buf.getvalue():
            super().enqueue_req(conn)  # bytes of the next request are read already
            return
        self._gathering[conn] = (time.monotonic() + REQUEST_SECONDS, bytearray())
        if not self._gather(conn):
            conn.sock.setblocking(False)
            self.poller.register(conn.sock, EVENT_READ, partial(self._readable, conn))

    def _readable(self, conn, _client) -> None:
        if self._gather(conn):
            self.poller.unregister(conn.sock)

    def _gather(self, conn) -> bool:
        """Read what has arrived; hand the connection on once the request is whole (or the
        client has closed). False while it is still coming."""
        _deadline, data = self._gathering[conn]
        while True:
            try:
                chunk = conn.sock.recv(65536, socket.MSG_DONTWAIT)
            except (BlockingIOError, InterruptedError):
                return False
            except OSError:
                chunk = b""
            data += chunk
            if not chunk or _whole(bytes(data)):
                break
        del self._gathering[conn]
        conn.init()  # the HTTP/1 parser over the socket (set blocking again)
        conn.parser.unreader.unread(bytes(data))
        conn.data_ready = True
        super().enqueue_req(conn)
        return True

    def murder_keepalived(self, force: bool = False) -> None:
        super().murder_keepalived(force)
        now = time.monotonic()
        for conn, (deadline, _data) in list(self._gathering.items()):
            if deadline <= now or force:
                del self._gathering[conn]
                with contextlib.suppress(OSError, KeyError, ValueError):
                    self.poller.unregister(conn.sock)
                with contextlib.suppress(OSError):
                    conn.sock.send(_TIMEOUT, socket.MSG_DONTWAIT)
                self.nr_conns -= 1
                conn.close()

    def finish_request(self, conn, fs) -> None:
        close = conn.close

        def linger_in_a_thread(graceful: bool = False) -> None:
            if graceful:
                self._closer.submit(close, True)
            else:
                close()

        conn.close = linger_in_a_thread
        super().finish_request(conn, fs)
