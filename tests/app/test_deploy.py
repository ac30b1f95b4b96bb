"""The deployment of docs/deploy.md, on this machine: nginx (TLS) in front of two gunicorn
workers on PostgreSQL; 100 bots recruited on Prolific take the study through the proxy while
one worker is killed with kill -9. Nothing is lost or stored twice, and every bot is sent
back to Prolific with its own completion code. Only 127.0.0.1; bounded in time."""

from __future__ import annotations

import csv
import io
import os
import shutil
import signal
import socket
import ssl
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import pytest
import yaml
from apphelpers import self_signed_certificate
from conftest import PROTOCOL

from emostudy.protocol import load_protocol
from emostudy.rawcsv import read_raw_csv
from study_app.bots import run_bots
from study_app.server import ServerProcess

DONE = "https://app.prolific.com/submissions/complete?cc={code}"
NGINX = shutil.which("nginx") or "/usr/sbin/nginx"

pytestmark = [pytest.mark.slow, pytest.mark.postgres]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _nginx_conf(folder: Path, port: int, app_port: int, key: Path, cert: Path) -> Path:
    """The reverse proxy of docs/deploy.md, with its paths in ``folder``."""
    user = "user root;\n" if os.geteuid() == 0 else ""
    temp = "".join(
        f"  {k}_temp_path {folder / k};\n"
        for k in ("client_body", "proxy", "fastcgi", "uwsgi", "scgi")
    )
    conf = folder / "nginx.conf"
    conf.write_text(f"""{user}worker_processes 1;
daemon off;
pid {folder / "nginx.pid"};
error_log {folder / "error.log"} warn;
events {{ worker_connections 1024; }}
http {{
  access_log off;
{temp}  upstream study {{ server 127.0.0.1:{app_port}; keepalive 32; }}
  server {{
    listen 127.0.0.1:{port} ssl;
    ssl_certificate {cert};
    ssl_certificate_key {key};
    client_max_body_size 64k;
    client_body_timeout 10s;
    location / {{
      proxy_pass http://study;
      proxy_http_version 1.1;
      proxy_set_header Connection "";
      proxy_set_header Host $host;
      proxy_set_header X-Forwarded-For $proxy_add_x_forwarded_for;
      proxy_set_header X-Forwarded-Proto $scheme;
      proxy_set_header X-Forwarded-Host $host;
    }}
  }}
}}
""")
    return conf


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def test_nginx_two_workers_postgresql_and_a_killed_worker(tmp_path, cards, postgres_server):
    from conftest import _fresh_pg_database

    if not Path(NGINX).exists() or shutil.which("openssl") is None:
        message = "nginx and openssl are needed (make sysdeps installs nginx-light)"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    spec = yaml.safe_load(PROTOCOL.read_text())
    spec["recruitment"] = {"platform": "prolific", "completion_url": DONE}
    protocol_file = tmp_path / "online.yaml"
    protocol_file.write_text(yaml.safe_dump(spec, allow_unicode=True, sort_keys=False))
    url = _fresh_pg_database(postgres_server)
    key, cert = self_signed_certificate(tmp_path)
    app_port, port = _free_port(), _free_port()
    env = {"EMOSTUDY_PROXY_HOPS": "1", "EMOSTUDY_SECURE_COOKIES": "1"}
    srv = ServerProcess(
        [
            "--protocol",
            str(protocol_file),
            "--stimuli",
            str(cards),
            "--database",
            url,
            "--workers",
            "2",
            "--threads",
            "8",
        ],
        instance=tmp_path / "instance",
        port=app_port,
        env=env,
        log=tmp_path / "server.log",
    )
    nginx = None
    with srv:
        try:
            nginx = subprocess.Popen(
                [
                    NGINX,
                    "-p",
                    str(tmp_path),
                    "-c",
                    str(_nginx_conf(tmp_path, port, app_port, key, cert)),
                ],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            proxy = f"https://127.0.0.1:{port}"
            context = ssl.create_default_context(cafile=str(cert))
            deadline = time.monotonic() + 20
            while True:
                try:
                    with urllib.request.urlopen(
                        proxy + "/consent", context=context, timeout=2
                    ) as resp:
                        cookie = resp.headers.get("Set-Cookie", "")
                        break
                except OSError:
                    assert time.monotonic() < deadline, "nginx did not come up"
                    time.sleep(0.2)
            assert "Secure" in cookie and "HttpOnly" in cookie  # TLS seen through the proxy
            results = []
            runner = threading.Thread(
                target=lambda: results.extend(
                    run_bots(
                        proxy, 100, seed=16, platform="prolific", cafile=str(cert), patience=120.0
                    )
                )
            )
            runner.start()
            time.sleep(8)  # the bots are under way
            workers = _children(srv.proc.pid)
            assert len(workers) == 2, workers
            os.kill(workers[0], signal.SIGKILL)  # gunicorn starts another
            runner.join(timeout=600)
            assert not runner.is_alive(), "the bots did not finish in 10 min"
        finally:
            if nginx is not None:
                nginx.terminate()
                nginx.wait(timeout=10)
    assert [r.error for r in results if r.error] == []
    assert any(r.retries for r in results)  # the kill was felt
    assert all(r.left_to == DONE.replace("{code}", r.completion_code) for r in results)
    out = tmp_path / "raw.csv"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "emostudy",
            "export",
            "--database",
            url,
            "--protocol",
            str(protocol_file),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    protocol = load_protocol(protocol_file)
    raw = read_raw_csv(out, protocol)  # rejects a (participant, trial) stored twice
    assert len(raw) == 100 * 92 and raw.groupby("participant_id").size().eq(92).all()
    rows = list(csv.DictReader(io.StringIO(out.read_text())))
    assert len({r["PROLIFIC_PID"] for r in rows}) == 100
