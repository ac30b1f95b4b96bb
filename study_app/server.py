"""Serve the app with a production WSGI server (waitress), in this process or a child."""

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

__all__ = ["serve", "ServerProcess", "free_port"]


def serve(app, host: str = "127.0.0.1", port: int = 5000, threads: int = 16) -> None:
    """Block serving ``app``. waitress: threaded, pure Python, no C build needed."""
    import waitress

    waitress.serve(app, host=host, port=port, threads=threads, connection_limit=1000,
                   channel_timeout=60, ident="emostudy", _quiet=True)


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


class ServerProcess:
    """``emostudy serve`` in a child process on 127.0.0.1, waited for and stopped on exit.

    >>> with ServerProcess(["--protocol", "p.yaml", "--stimuli", "s/"], instance="i") as srv:
    ...     run_bots(srv.url, 2, seed=1)                           # doctest: +SKIP
    """

    def __init__(self, serve_args: Sequence[str], instance: str | Path, port: int | None = None,
                 env: dict[str, str] | None = None, log: str | Path | None = None,
                 startup_timeout: float = 30.0):
        self.port = port or free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.args = [sys.executable, "-m", "emostudy", "serve", *serve_args,
                     "--instance", str(instance), "--host", "127.0.0.1",
                     "--port", str(self.port)]
        self.env = {**os.environ, **(env or {})}
        self.log = Path(log) if log else None
        self.startup_timeout = startup_timeout
        self.proc: subprocess.Popen | None = None

    def start(self) -> ServerProcess:
        out = open(self.log, "ab") if self.log else subprocess.DEVNULL  # noqa: SIM115
        self.proc = subprocess.Popen(self.args, env=self.env, stdout=out,
                                     stderr=subprocess.STDOUT)
        deadline = time.monotonic() + self.startup_timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"emostudy serve exited with {self.proc.returncode}"
                                   + (f"; see {self.log}" if self.log else ""))
            try:
                with urllib.request.urlopen(self.url + "/healthz", timeout=1) as r:
                    if r.status == 200:
                        return self
            except OSError:
                time.sleep(0.1)
        self.stop()
        raise RuntimeError(f"emostudy serve did not answer on {self.url} in "
                           f"{self.startup_timeout:.0f} s")

    def kill(self) -> None:
        """SIGKILL, as a crash or power cut would stop it: no clean-up runs."""
        if self.proc and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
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
