"""``emostudy live --browser``: the page's webcam (getUserMedia) posts frames to the server;
a real-face video through Chromium's fake camera drives the character. Posted frames are
hostile input: token, size, format and dimensions are checked."""

from __future__ import annotations

import http.client
import io
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import launch_chromium, need_chromium
from PIL import Image

from emostudy.chromium import FAKE_CAMERA_FLAGS
from stimuli_gen.frontend.live import LiveStats
from stimuli_gen.frontend.live_web import BrowserFrames, FrameError, LatestFrame, serve

ROOT = Path(__file__).resolve().parents[2]


def _jpeg(w: int, h: int) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.full((h, w, 3), 128, np.uint8)).save(buf, format="JPEG")
    return buf.getvalue()


@pytest.mark.parametrize(
    "body, why",
    [
        (b"GIF89a" + bytes(100), "not a JPEG"),
        (_jpeg(64, 64)[:40], "cannot be decoded"),
        (_jpeg(2100, 20), "2100x20 is outside 16..2048"),
        (_jpeg(8, 8), "8x8 is outside"),
    ],
)
def test_bad_frames_are_refused(body, why):
    with pytest.raises(FrameError, match=why):
        BrowserFrames.decode(body)
    assert BrowserFrames.decode(_jpeg(64, 48)).shape == (48, 64, 3)


@pytest.fixture
def camera_server():
    """The live server with a camera, and a stand-in pipeline that takes its frames
    (``camera.taken``)."""
    import threading

    camera = BrowserFrames(idle_s=30.0)
    camera.taken = []
    consumer = threading.Thread(target=lambda: camera.taken.extend(camera), daemon=True)
    consumer.start()
    server = serve(LatestFrame(), LiveStats(), 0, "tess", "blendshape", camera=camera)
    yield camera, server.server_address[1]
    camera.close()
    server.shutdown()
    server.server_close()


def _post(port: int, body: bytes, headers: dict) -> tuple[int, bytes]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    conn.putrequest("POST", "/frame")
    for k, v in headers.items():
        conn.putheader(k, v)
    conn.endheaders()
    if body:
        conn.send(body)
    resp = conn.getresponse()
    out = resp.status, resp.read()
    conn.close()
    return out


def test_the_page_carries_the_token_and_frames_need_it(camera_server):
    camera, port = camera_server
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    conn.request("GET", "/")
    page = conn.getresponse().read().decode()
    assert f'data-token="{camera.token}"' in page and "/camera.js" in page
    conn.request("GET", "/camera.js")
    assert b"getUserMedia" in conn.getresponse().read()
    body = _jpeg(64, 48)
    ok = {"Content-Length": str(len(body)), "X-Live-Token": camera.token}
    assert _post(port, body, {**ok, "X-Live-Token": "forged"})[0] == 403
    assert _post(port, body, {"Content-Length": str(len(body))})[0] == 403
    assert _post(port, b"", {"X-Live-Token": camera.token})[0] == 411
    assert _post(port, b"", {**ok, "Content-Length": "99999999"})[0] == 413
    assert _post(port, b"", {**ok, "Content-Length": "²"})[0] == 411
    assert _post(port, b"\x00" * 64, {**ok, "Content-Length": "64"})[0] == 400
    assert camera.received == 0
    assert _post(port, body, ok)[0] == 200
    assert camera.received == 1
    _until(lambda: camera.taken)
    assert camera.taken[0].shape == (48, 64, 3)


def _until(ready, seconds: float = 5.0) -> None:
    deadline = time.monotonic() + seconds
    while not ready():
        assert time.monotonic() < deadline
        time.sleep(0.01)


def test_a_frame_is_answered_when_the_pipeline_takes_it():
    """The page sends its next frame when the POST is answered: the answer waits for the
    pipeline to take the frame, so the page never captures and uploads frames that would
    only replace each other (at most ``wait_s`` when nothing takes it)."""
    import threading

    camera = BrowserFrames()
    frame = np.zeros((20, 20, 3), np.uint8)
    t0 = time.monotonic()
    camera.put(frame, wait_s=0.4)  # nobody takes it: the bound
    assert 0.35 < time.monotonic() - t0 < 2
    taker = threading.Timer(0.3, lambda: next(iter(camera)))
    taker.start()
    t0 = time.monotonic()
    camera.put(frame, wait_s=5.0)  # taken after 0.3 s
    assert 0.25 < time.monotonic() - t0 < 2.5
    taker.join()
    t0 = time.monotonic()
    camera.put(frame)  # no wait asked: at once
    assert time.monotonic() - t0 < 0.2 and camera.received == 3


def test_a_stalled_upload_does_not_hold_the_server(camera_server):
    """A client that promises a body and sends half of it is dropped after the handler's
    timeout, while others are served."""
    import socket

    camera, port = camera_server
    stalled = socket.create_connection(("127.0.0.1", port))
    stalled.sendall(
        b"POST /frame HTTP/1.1\r\nHost: x\r\nX-Live-Token: "
        + camera.token.encode()
        + b"\r\nContent-Length: 5000\r\n\r\n"
        + b"\xff\xd8"
        + bytes(100)
    )
    t0 = time.monotonic()
    body = _jpeg(64, 48)
    assert (
        _post(port, body, {"Content-Length": str(len(body)), "X-Live-Token": camera.token})[0]
        == 200
    )
    assert time.monotonic() - t0 < 2
    stalled.settimeout(15)
    assert stalled.recv(200).startswith(b"HTTP/1.0 408")  # after the handler's 5 s
    stalled.close()
    assert camera.received == 1
    _until(lambda: camera.taken)


def test_the_camera_ends_when_frames_stop():
    camera = BrowserFrames(idle_s=0.3)
    camera.put(np.zeros((20, 20, 3), np.uint8))
    t0 = time.monotonic()
    assert len(list(camera)) == 1
    assert 0.25 < time.monotonic() - t0 < 3


@pytest.fixture(scope="module")
def fake_camera_file(tmp_path_factory) -> Path:
    """Grace Hopper's portrait under a moving camera as a Y4M file (Chromium's fake
    capture plays it in a loop)."""
    from stimuli_gen.frontend.samples import real_face_clip
    from stimuli_gen.render.video import write_y4m

    return write_y4m(real_face_clip(48), tmp_path_factory.mktemp("camera") / "hopper.y4m")


@pytest.mark.browser
@pytest.mark.slow
def test_the_browser_camera_drives_the_character(fake_camera_file, tmp_path):
    need_chromium()
    import socket

    from playwright.sync_api import sync_playwright

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "emostudy",
            "live",
            "--browser",
            "--character",
            "tess",
            "--method",
            "blendshape",
            "--port",
            str(port),
            "--seconds",
            "25",
            "--size",
            "256",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    camera = (*FAKE_CAMERA_FLAGS, f"--use-file-for-fake-video-capture={fake_camera_file}")
    stats = {}
    try:
        with sync_playwright() as pw:
            ctx = launch_chromium(pw, tmp_path / "profile", camera)
            page = ctx.new_page()
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                try:
                    page.goto(f"http://127.0.0.1:{port}/")
                    break
                except Exception:  # the server is still starting
                    time.sleep(0.5)
            while time.monotonic() < deadline:
                stats = json.loads(page.request.get(f"http://127.0.0.1:{port}/stats.json").text())
                if stats["frames_shown"] >= 30:
                    break
                time.sleep(0.5)
            status = page.locator("#camera-status").inner_text()
            frame = page.request.get(f"http://127.0.0.1:{port}/frame.jpg")
            jpeg = frame.body()
            ctx.close()
        assert stats["frames_shown"] >= 30, (stats, status)
        assert "frames sent" in status
        assert stats["frames_without_face"] <= stats["frames_shown"] // 4, stats
        assert frame.status == 200 and jpeg[:2] == b"\xff\xd8"
        out, err = proc.communicate(timeout=40)  # ends: --seconds, or no frames for 10 s
        assert proc.returncode == 0, err
        assert "frames shown" in out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
