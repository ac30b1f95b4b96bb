"""Serve the app with a production WSGI server (gunicorn), in this process or a child."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Sequence
from pathlib import Path

__all__ = ["serve", "ServerProcess", "free_port", "freeze_startup_objects", "check_port_free"]


def freeze_startup_objects() -> None:
    """Keep what the app made at startup out of the garbage collector's full passes.

    The protocol, manifest, SQLAlchemy and Flask objects live as long as the worker, and a
    full (generation 2) collection walks all of them: 70-80 ms with every thread stopped,
    which was the p99 of a submit under 100 participants. Frozen, a full pass takes 2 ms.
    """
    import gc

    gc.collect()
    gc.freeze()


def serve(
    app, host: str = "127.0.0.1", port: int = 5000, workers: int = 1, threads: int = 16
) -> None:
    """Block serving ``app`` with gunicorn's threaded workers.

    (waitress was tried first: with more than one thread its throughput fell to a third under
    20 concurrent sessions, see docs/benchmarks.md.) Workers are processes, one per core
    by default, with SQLite too (its writers take turns on a lock file, see ``db``); each
    runs at most two requests at once (``security.ExecutionSlots``), and its threads wait
    for slow clients.

    Each worker listens on a socket of its own (``SO_REUSEPORT``), and the kernel spreads
    new connections evenly over them. On one shared socket, whichever worker woke first
    took the connection, and a browser (or nginx) keeps its connection: one worker of two
    served 60-75 % of 100 participants' answers, and its queue was the submit's p99
    (docs/benchmarks.md). A second server on the same port would then share it silently,
    so :func:`check_port_free` refuses to start on a port in use, as a plain bind would.
    """
    from gunicorn.app.base import BaseApplication

    def post_fork(_server, _worker) -> None:
        # The app (and its engine) was made before the fork: a child must not use the
        # parent's database connections.
        from study_app import db

        db.after_fork(app.extensions["emostudy"].engine)
        freeze_startup_objects()

    class _Server(BaseApplication):
        def load_config(self) -> None:
            for key, value in {
                "bind": f"{host}:{port}",
                "workers": workers,
                "threads": threads,
                "worker_class": "study_app.gthread_guard.GuardedThreadWorker",
                "timeout": 60,
                "graceful_timeout": 10,
                "keepalive": 30,
                "reuse_port": True,
                "accesslog": None,
                "errorlog": "-",
                "loglevel": "warning",
                "preload_app": False,
                "post_fork": post_fork,
            }.items():
                self.cfg.set(key, value)

        def load(self):
            return app

    _Server().run()


def check_port_free(host: str, port: int) -> None:
    """Raise OSError if something listens on ``host:port`` (another ``emostudy serve``
    included, whose workers' ``SO_REUSEPORT`` sockets would let a second one share it).
    ``SO_REUSEADDR`` lets the test bind past connections of an earlier server that are
    closing (TIME_WAIT); on Linux it still fails where a socket listens."""
    for family, kind, proto, _, address in socket.getaddrinfo(host, port, type=socket.SOCK_STREAM):
        with socket.socket(family, kind, proto) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind(address)
            except OSError as exc:
                raise OSError(
                    exc.errno,
                    f"{host}:{port} is in use ({exc.strerror}): "
                    f"stop the server there or choose another --port",
                ) from None


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


class ServerProcess:
    """``emostudy serve`` in a child process on 127.0.0.1, waited for and stopped on exit.

    >>> import tempfile, urllib.request
    >>> args = ["--protocol", "protocols/mm23.yaml", "--workers", "1"]   # and --stimuli DIR
    >>> with ServerProcess(args, instance=tempfile.mkdtemp()) as srv:
    ...     urllib.request.urlopen(srv.url + "/healthz").status
    200
    """

    def __init__(
        self,
        serve_args: Sequence[str],
        instance: str | Path,
        port: int | None = None,
        env: dict[str, str] | None = None,
        log: str | Path | None = None,
        startup_timeout: float = 30.0,
        command: Sequence[str] | None = None,
    ):
        self.port = port or free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.args = [
            sys.executable,
            "-m",
            "emostudy",
            "serve",
            *serve_args,
            "--instance",
            str(instance),
            "--host",
            "127.0.0.1",
            "--port",
            str(self.port),
        ]
        if command is not None:  # another server for the same app (benchmarks compare them)
            self.args = [a.replace("{port}", str(self.port)) for a in command]
        self.env = {**os.environ, **(env or {})}
        self.log = Path(log) if log else None
        self.startup_timeout = startup_timeout
        self.proc: subprocess.Popen | None = None

    def start(self) -> ServerProcess:
        out = open(self.log, "ab") if self.log else subprocess.DEVNULL  # noqa: SIM115
        # A session of its own, so that kill() takes the master and its workers at once.
        self.proc = subprocess.Popen(
            self.args, env=self.env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
        )
        deadline = time.monotonic() + self.startup_timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(
                    f"emostudy serve exited with {self.proc.returncode}"
                    + (f"; see {self.log}" if self.log else "")
                )
            try:
                with urllib.request.urlopen(self.url + "/healthz", timeout=1) as r:
                    if r.status == 200:
                        return self
            except OSError:
                time.sleep(0.1)
        self.stop()
        raise RuntimeError(
            f"emostudy serve did not answer on {self.url} in {self.startup_timeout:.0f} s"
        )

    def kill(self) -> None:
        """SIGKILL to every process of the server, as a crash would stop it: no clean-up."""
        if self.proc and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)

    def stop(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.kill()

    def __enter__(self) -> ServerProcess:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
