"""``emostudy live --video``: serves preview frames on 127.0.0.1 and stops by itself."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("moderngl")
ROOT = Path(__file__).resolve().parents[2]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def clip(tmp_path_factory) -> Path:
    from stimuli_gen.frontend.samples import real_face_clip
    from stimuli_gen.render.video import encode_mp4

    path = tmp_path_factory.mktemp("live") / "hopper.mp4"
    encode_mp4(real_face_clip(96), path, fps=24.0)  # 4 s
    return path


def _get(url: str) -> tuple[int, bytes]:
    try:
        with urllib.request.urlopen(url, timeout=5) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read()


def _start_live(clip: Path, method: str, port: int, record: Path) -> subprocess.Popen:
    """``emostudy live --video`` on tess, previewed on ``port`` and recorded."""
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "emostudy",
            "live",
            "--video",
            str(clip),
            "--character",
            "tess",
            "--method",
            method,
            "--port",
            str(port),
            "--record",
            str(record),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


@pytest.mark.slow
def test_live_serves_frames_and_stops_cleanly(clip, tmp_path):
    port = _free_port()
    base = f"http://127.0.0.1:{port}"
    record = tmp_path / "live.mp4"
    proc = _start_live(clip, "blendshape", port, record)
    try:
        deadline, jpeg = time.monotonic() + 60, None
        while time.monotonic() < deadline and jpeg is None:
            try:
                status, body = _get(base + "/frame.jpg")
                jpeg = body if status == 200 else None
            except OSError:
                pass
            time.sleep(0.1)
        assert jpeg is not None and jpeg[:2] == b"\xff\xd8"  # a JPEG
        status, page = _get(base + "/")
        assert status == 200 and b"/stream.mjpg" in page
        stats = json.loads(_get(base + "/stats.json")[1])
        assert stats["frames_shown"] >= 1 and set(stats["ms"]) >= {"track", "render"}
        assert _get(base + "/nope")[0] == 404
        with urllib.request.urlopen(base + "/stream.mjpg", timeout=5) as r:
            assert r.headers["Content-Type"].startswith("multipart/x-mixed-replace")
            head = r.read(200)
        assert head.startswith(b"--frame\r\nContent-Type: image/jpeg") and b"\xff\xd8" in head
    finally:
        out, err = proc.communicate(timeout=60)  # ends with the video
    assert proc.returncode == 0, err
    assert "frames shown" in out and record.is_file()
    from stimuli_gen.render.video import read_frames

    frames, fps = read_frames(record)
    assert fps == 24.0 and len(frames) >= 48
    # The preview: the input on the left, the character (its background) on the right.
    assert np.abs(frames[10][:, -50:].astype(int).mean() - 236) < 20


def test_live_refuses_a_missing_video(tmp_path):
    run = subprocess.run(
        [sys.executable, "-m", "emostudy", "live", "--video", str(tmp_path / "absent.mp4")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 2 and "absent.mp4: no such video file" in run.stderr


def test_live_holds_a_lost_face_then_returns_to_neutral():
    from stimuli_gen.frontend.live import LivePipeline
    from stimuli_gen.frontend.samples import real_face_clip

    pipe = LivePipeline("kip", "baseline", size=64, fps=10.0)
    face = real_face_clip(2)
    blank = np.full_like(face[0], 128)
    for frame in face:
        _, _, found = pipe(frame)
        assert found
    seen = pipe.controls.copy()
    assert not np.allclose(seen, pipe.neutral)
    shown = []
    for _ in range(9):  # 0.9 s without a face at 10 fps
        _, ms, found = pipe(blank)
        assert not found and ms["solution"] == 0.0
        shown.append(pipe.controls.copy())
    assert all(np.allclose(c, seen) for c in shown[:5])  # held for 0.5 s
    assert not np.allclose(shown[6], seen) and not np.allclose(shown[6], pipe.neutral)
    assert np.allclose(shown[-1], pipe.neutral)  # neutral after 0.75 s
    _, _, found = pipe(face[-1])  # found again
    assert found and not np.allclose(pipe.controls, pipe.neutral)


def test_a_failed_live_run_leaves_no_recording(tmp_path):
    from stimuli_gen.frontend.live import LivePipeline, run_live
    from stimuli_gen.frontend.samples import real_face_clip

    def frames():
        yield from real_face_clip(3)
        raise OSError("the camera went away")

    record = tmp_path / "out.mp4"
    with pytest.raises(OSError, match="camera went away"):
        run_live(
            frames(),
            24.0,
            LivePipeline("nova", "baseline", size=64),
            record=record,
            paced=False,
            log=lambda _: None,
        )
    assert list(tmp_path.iterdir()) == []


def test_every_followed_frame_is_shown_and_recorded_in_order(tmp_path):
    """The two stages (following in a thread, render and preview in the caller's) drop
    nothing between them: unpaced, every frame is shown once and recorded, in order."""
    from stimuli_gen.frontend.live import LivePipeline, run_live
    from stimuli_gen.render.video import read_frames

    levels = [20 + 18 * k for k in range(12)]  # no face: each a plain grey
    frames = [np.full((96, 128, 3), v, np.uint8) for v in levels]
    record = tmp_path / "out.mp4"
    stats = run_live(
        iter(frames),
        24.0,
        LivePipeline("nova", "baseline", size=64),
        record=record,
        paced=False,
        log=lambda _: None,
    )
    assert stats.frames_read == stats.frames_shown == 12 and stats.done
    got, _ = read_frames(record)
    assert len(got) == 12
    left = got[:, 4:60, 4:80].reshape(12, -1).mean(1)  # the input's side
    assert np.all(np.abs(left - levels) < 6), left.round(1)


def test_a_failure_while_showing_ends_the_run_without_a_recording(tmp_path):
    from stimuli_gen.frontend.live import LivePipeline, run_live
    from stimuli_gen.frontend.samples import real_face_clip

    pipe = LivePipeline("nova", "baseline", size=64)
    calls = []

    def render(controls):
        calls.append(1)
        if len(calls) == 3:
            raise RuntimeError("the GL context was lost")
        return type(pipe).render(pipe, controls)

    pipe.render = render
    record = tmp_path / "out.mp4"
    with pytest.raises(RuntimeError, match="context was lost"):
        run_live(
            iter(real_face_clip(24)), 24.0, pipe, record=record, paced=False, log=lambda _: None
        )
    assert len(calls) == 3 and list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_ctrl_c_ends_a_live_run_and_keeps_its_recording(clip, tmp_path):
    """Ctrl-C is how a camera session ends: with the two stages running, the follower is
    stopped, the process exits 0 and the recording holds the frames shown."""
    import contextlib
    import re
    import signal

    from stimuli_gen.render.video import read_frames

    port = _free_port()
    record = tmp_path / "live.mp4"
    proc = _start_live(clip, "baseline", port, record)
    try:
        deadline, shown = time.monotonic() + 60, 0
        while time.monotonic() < deadline and shown < 10:
            with contextlib.suppress(OSError):  # the server is still starting
                shown = json.loads(_get(f"http://127.0.0.1:{port}/stats.json")[1])["frames_shown"]
            time.sleep(0.05)
        assert shown >= 10
        proc.send_signal(signal.SIGINT)
    finally:
        out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    total = int(re.search(r"(\d+) of \d+ frames shown", out).group(1))
    assert total < 96  # it stopped before the video ended
    frames, _ = read_frames(record)
    # Every frame shown is recorded, but for one that Ctrl-C stopped after it was counted
    # as shown and before it reached the writer (a write itself is never cut off).
    assert total - 1 <= len(frames) <= total


def test_ctrl_c_while_a_frame_is_recorded_keeps_a_whole_recording(tmp_path, monkeypatch):
    """SIGINT that arrives while a frame goes to ffmpeg waits for the write: raised inside
    imageio-ffmpeg's writer, it killed ffmpeg and left a file without its index."""
    import signal

    from stimuli_gen.frontend import live
    from stimuli_gen.frontend.samples import real_face_clip
    from stimuli_gen.render.video import read_frames

    real, calls = live._record, []

    def interrupted(*args):
        calls.append(1)
        if len(calls) == 3:
            signal.raise_signal(signal.SIGINT)  # as Ctrl-C would, mid-write
        return real(*args)

    monkeypatch.setattr(live, "_record", interrupted)
    record = tmp_path / "out.mp4"
    # (A shell's background job starts with SIGINT ignored: what is put back is what was.)
    before = signal.getsignal(signal.SIGINT)
    stats = live.run_live(
        iter(real_face_clip(8)),
        24.0,
        live.LivePipeline("nova", "baseline", size=64),
        record=record,
        paced=False,
        log=lambda _: None,
    )
    assert stats.frames_shown == 3
    frames, _ = read_frames(record)
    assert len(frames) == 3  # the frame on its way is in the file
    assert signal.getsignal(signal.SIGINT) is before  # put back
