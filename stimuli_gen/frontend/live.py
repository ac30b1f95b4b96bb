"""``emostudy live``: a character follows a face from a video file or a camera, in real time.

The camera is a local device (``--camera N``) or the browser's (``--browser``): the page
captures the webcam with ``getUserMedia`` and posts its frames as JPEG to ``/frame``, one
at a time (the next when the last was taken), so that any machine with a browser works.

Frames are read as a stream at their own pace (a file is not read faster than it plays;
when the pipeline falls behind, frames are dropped, and the rate reached is reported). Each
frame goes: tracker (detect or follow, 478 points) → MediaPipe's blendshape network (52
weights) → the chosen method → the character rendered. A side-by-side preview (the input with its
landmarks | the character) with each stage's latency is served as MJPEG at
``http://127.0.0.1:PORT/`` (``/stats.json`` gives the numbers); ``record`` saves the
preview as H.264.

The methods, one frame at a time:
- ``blendshape``: the autoregressive network, one step per frame (its history carried);
- ``interpolation``: the classifier, features and transfer networks on every frame (each
  frame a keyframe, so the rate shown is the keyframe rate it can reach);
- ``baseline``: the correspondence map of the 52 weights.
"""

from __future__ import annotations

import contextlib
import signal
import threading
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from PIL import Image, ImageDraw

from stimuli_gen.frontend.live_web import BrowserFrames, LatestFrame, serve

if TYPE_CHECKING:
    from stimuli_gen.frontend.tracker import Face
from stimuli_gen.methods.base import Frame

__all__ = ["LivePipeline", "LiveStats", "frame_source", "run_live"]

STAGES = ("track", "blendshapes", "solution", "render")


def frame_source(
    video: str | None = None, camera: int | None = None
) -> tuple[Iterator[np.ndarray], float]:
    """(frames as H × W × 3 uint8, frames per second) from a file or /dev/video<camera>."""
    import imageio_ffmpeg

    if (video is None) == (camera is None):
        raise ValueError("give one of a video file or a camera number")
    if video is not None:
        if not Path(video).is_file():
            raise FileNotFoundError(f"{video}: no such video file")
        reader = imageio_ffmpeg.read_frames(str(video), pix_fmt="rgb24")
    else:
        device = f"/dev/video{camera}"
        if not Path(device).exists():
            raise FileNotFoundError(f"{device}: no such camera")
        reader = imageio_ffmpeg.read_frames(device, pix_fmt="rgb24", input_params=["-f", "v4l2"])
    meta = next(reader)
    w, h = meta["size"]
    fps = float(meta.get("fps") or 30.0)
    return (np.frombuffer(f, np.uint8).reshape(h, w, 3) for f in reader), fps


class LivePipeline:
    """One frame in, the character's picture out, with the time of each stage."""

    def __init__(
        self,
        character: str,
        method: str,
        size: int = 384,
        models_dir: str | Path | None = None,
        fps: float = 24.0,
        spin: bool = True,
    ):
        from stimuli_gen.characters.assets_io import character as built_character
        from stimuli_gen.frontend.blendshapes import FaceBlendshapes
        from stimuli_gen.frontend.tracker import FaceTracker
        from stimuli_gen.methods.base import make_method
        from stimuli_gen.methods.models import MODELS_DIR, Models
        from stimuli_gen.render.renderer import Renderer

        self.models = Models(models_dir or MODELS_DIR)
        # Ours, or an imported one of the library in use (an unknown id is a clear error).
        self.character, self.method = built_character(character), method
        self.solver = make_method(method, self.models, [character])
        self.solver.start()
        # Two threads for the face mesh, the longest stage (13 ms in one thread, 11 ms in
        # two). ``spin`` off when a browser on the same machine sends the frames: its
        # threads then sleep instead of spinning, and leave the cores to the browser.
        self.tracker = FaceTracker(threads=2, spin=spin)
        self.blendshapes = FaceBlendshapes()
        self.renderer = Renderer(size, samples=0)
        self.face: Face | None = None
        self.neutral = self.character.rig.vector({})
        self.controls = self.last_seen = self.neutral
        self.fps, self.frames_without_face = fps, 0

    def solve(self, frame: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """The character's controllers for one frame whose face is ``self.face`` and whose
        estimated ARKit weights are ``weights``, by this pipeline's method."""
        face = Frame(weights, tracked=True)
        if self.solver.reads & {"image", "landmarks"}:
            if self.face is None:
                raise ValueError(f"{self.method} reads the picture: follow() a face first")
            # Only for the methods that read the picture: the landmarks registered to the
            # study frame, the face cropped as the human-face classifier reads faces.
            from stimuli_gen.frontend.registration import study_points
            from stimuli_gen.frontend.tracker import eye_centres, to68
            from stimuli_gen.render.snapshots import face_input

            points = to68(self.face.points)
            face.landmarks = study_points(points)
            face.image = face_input(frame, points, eye_centres(self.face.points))
        return self.solver.step(face)[self.character.id]

    def follow(self, frame: np.ndarray) -> tuple[dict[str, float], bool]:
        """Track the face in ``frame`` and set ``self.controls`` by the method: ({stage:
        ms} of the stages before the render, a face was found)."""
        from stimuli_gen.frontend.takes import kept

        ms = {}
        t0 = time.perf_counter()
        self.face = self.tracker.step(frame, self.face)
        t1 = time.perf_counter()
        ms["track"] = 1000 * (t1 - t0)
        if self.face is not None:
            w = self.blendshapes(self.face.points)
            t2 = time.perf_counter()
            self.controls = self.solve(frame, w)
            t3 = time.perf_counter()
            ms["blendshapes"], ms["solution"] = 1000 * (t2 - t1), 1000 * (t3 - t2)
            self.last_seen, self.frames_without_face = self.controls, 0
        else:
            # The dropped-face policy of the build (frontend.kept): hold, then neutral.
            self.frames_without_face += 1
            k = kept(self.frames_without_face / self.fps)
            self.controls = self.neutral + k * (self.last_seen - self.neutral)
            ms["blendshapes"] = ms["solution"] = 0.0
        return ms, self.face is not None

    def render(self, controls: np.ndarray) -> tuple[np.ndarray, float]:
        """(the character posed by ``controls``, ms it took)."""
        t0 = time.perf_counter()
        out = self.character.render(self.renderer, controls)
        return out, 1000 * (time.perf_counter() - t0)

    def __call__(self, frame: np.ndarray) -> tuple[np.ndarray, dict[str, float], bool]:
        """(character image, {stage: ms}, a face was found): :meth:`follow`, then
        :meth:`render`, in this thread."""
        ms, found = self.follow(frame)
        out, ms["render"] = self.render(self.controls)
        return out, ms, found


def preview(
    frame: np.ndarray,
    character: np.ndarray,
    points: np.ndarray | None,
    ms: dict[str, float],
    fps: float,
    method: str,
) -> np.ndarray:
    """The input (scaled to the character's height, its landmarks drawn) beside the
    character, with the latencies written under them."""
    size = character.shape[0]
    h, w = frame.shape[:2]
    scale = size / h
    left = Image.fromarray(frame).resize(
        (max(1, round(w * scale)), size), Image.Resampling.BILINEAR
    )
    draw = ImageDraw.Draw(left)
    if points is not None:
        for x, y in points * scale:
            draw.ellipse([x - 1.5, y - 1.5, x + 1.5, y + 1.5], fill=(60, 230, 90))
    canvas = Image.new("RGB", (left.width + size, size + 22), (20, 20, 24))
    canvas.paste(left, (0, 0))
    canvas.paste(Image.fromarray(character), (left.width, 0))
    text = "  ".join(f"{k} {v:5.1f} ms" for k, v in ms.items())
    ImageDraw.Draw(canvas).text(
        (6, size + 5), f"{method}  {fps:4.1f} fps  {text}", fill=(230, 230, 230)
    )
    return np.asarray(canvas)


@dataclass
class LiveStats:
    frames_read: int = 0
    frames_shown: int = 0
    frames_without_face: int = 0
    started: float = field(default_factory=time.monotonic)
    ms: dict = field(default_factory=dict)  # stage -> mean ms
    source_fps: float = 0.0
    done: bool = False

    def rate(self) -> float:
        return self.frames_shown / max(time.monotonic() - self.started, 1e-9)

    def to_dict(self) -> dict:
        return {
            "frames_read": self.frames_read,
            "frames_shown": self.frames_shown,
            "frames_without_face": self.frames_without_face,
            "fps": round(self.rate(), 2),
            "source_fps": self.source_fps,
            "ms": {k: round(v, 2) for k, v in self.ms.items()},
            "done": self.done,
        }


class _Follower(threading.Thread):
    """The first stage of ``run_live``, in a thread of its own: frames read at their pace
    (dropped when behind), the face tracked and the method's controls solved, while the
    caller's thread renders and shows the frame before. One frame waits between the stages
    at most, so every frame followed is shown, in order. The renderer's GL context stays
    in the caller's thread: an EGL context is current in one thread at a time."""

    def __init__(
        self,
        frames: Iterable[np.ndarray],
        fps: float,
        pipeline: LivePipeline,
        stats: LiveStats,
        paced: bool,
        seconds: float | None,
    ):
        import queue

        super().__init__(daemon=True, name="live-follower")
        self.frames, self.fps, self.pipeline, self.stats = frames, fps, pipeline, stats
        self.paced, self.seconds = paced, seconds
        self.followed: queue.Queue = queue.Queue(maxsize=1)
        self.stop = threading.Event()
        self.error: BaseException | None = None

    def _hand_over(self, item) -> bool:
        import queue

        while not self.stop.is_set():
            try:
                self.followed.put(item, timeout=0.1)
                return True
            except queue.Full:
                pass
        return False

    def run(self) -> None:
        from stimuli_gen.frontend.tracker import to68

        pipeline, stats, fps = self.pipeline, self.stats, self.fps
        try:
            start = time.monotonic()
            for k, frame in enumerate(self.frames):
                stats.frames_read = k + 1
                due = start + k / fps
                now = time.monotonic()
                if self.stop.is_set() or (self.seconds is not None and now - start >= self.seconds):
                    break
                if self.paced and now > due + 1.0 / fps:
                    continue  # behind: drop this frame
                if self.paced and now < due:
                    time.sleep(due - now)
                ms, found = pipeline.follow(frame)
                stats.frames_without_face += not found
                points = to68(pipeline.face.points) if pipeline.face is not None else None
                if not self._hand_over((frame, pipeline.controls.copy(), points, ms)):
                    break
        except BaseException as exc:  # raised again in the caller's thread
            self.error = exc
        finally:
            self._hand_over(None)

    def halt(self) -> None:
        self.stop.set()
        if isinstance(self.frames, BrowserFrames):
            self.frames.close()  # wakes a wait for the next frame
        self.join(timeout=10)


class _CtrlC:
    """Ctrl-C, held off while the recording is written to.

    imageio-ffmpeg's writer kills ffmpeg when a KeyboardInterrupt is raised inside it
    (while a frame is on its way, or while it waits for ffmpeg to finish the file), and
    the file is left without its index (the moov atom): no player opens it. So in the
    main thread SIGINT raises at once only outside :meth:`held`; inside, it raises when
    the block ends."""

    def __init__(self) -> None:
        self.holding = self.pending = False
        self.previous: Any = None  # the SIGINT handler before ours

    def __enter__(self) -> _CtrlC:
        if threading.current_thread() is threading.main_thread():
            self.previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)

    def _handle(self, _signum, _frame) -> None:
        if self.holding:
            self.pending = True
        else:
            raise KeyboardInterrupt

    @contextlib.contextmanager
    def held(self) -> Iterator[None]:
        self.holding = True
        try:
            yield
        finally:
            self.holding = False
        if self.pending:
            self.pending = False
            raise KeyboardInterrupt


def run_live(
    frames: Iterable[np.ndarray],
    fps: float,
    pipeline: LivePipeline,
    port: int | None = None,
    record: str | Path | None = None,
    seconds: float | None = None,
    paced: bool = True,
    log=print,
) -> LiveStats:
    """Drive ``pipeline`` with ``frames`` at their real pace until they end (or
    ``seconds``); serve the preview on ``port`` and record it to ``record``.

    Two stages: tracking and the method's solution in a :class:`_Follower` thread, the
    render, preview and recording here. In turn, one frame took the sum of their times;
    the browser's camera reached 23 frames/s on 2 cores with half a core idle
    (docs/benchmarks.md)."""
    stats, latest = LiveStats(source_fps=fps), LatestFrame()
    camera = frames if isinstance(frames, BrowserFrames) else None
    paced = paced and camera is None  # the browser's frames come in real time
    server = (
        serve(latest, stats, port, pipeline.character.id, pipeline.method, camera=camera)
        if port is not None
        else None
    )
    if server is not None:
        log(f"preview at http://127.0.0.1:{server.server_address[1]}/")
    follower = _Follower(frames, fps, pipeline, stats, paced, seconds)
    writer: Any = None
    tmp: Path | None = None
    failed = False
    sums = dict.fromkeys(STAGES, 0.0)
    with _CtrlC() as ctrl_c:
        try:
            follower.start()
            while (item := follower.followed.get()) is not None:
                frame, controls, points, ms = item
                image, ms["render"] = pipeline.render(controls)
                stats.frames_shown += 1
                for s in STAGES:
                    sums[s] += ms[s]
                stats.ms = {s: sums[s] / stats.frames_shown for s in STAGES}
                view = preview(frame, image, points, ms, stats.rate(), pipeline.method)
                latest.put(view)
                if record is not None:
                    with ctrl_c.held():
                        writer, tmp = _record(writer, tmp, record, view, fps)
            if follower.error is not None:
                raise follower.error
        except KeyboardInterrupt:
            pass  # Ctrl-C: how a camera session ends
        except BaseException:
            failed = True
            raise
        finally:
            follower.halt()
            stats.done = True
            latest.close()
            if camera is not None:
                camera.close()
            if writer is not None and tmp is not None and record is not None:
                with contextlib.suppress(KeyboardInterrupt), ctrl_c.held():
                    writer.close()  # a second Ctrl-C waits for it
                if failed:  # no half-written recording
                    tmp.unlink(missing_ok=True)
                else:
                    tmp.replace(record)
            if server is not None:
                server.shutdown()
                server.server_close()
    return stats


def _record(
    writer: Any, tmp: Path | None, record: str | Path, view: np.ndarray, fps: float
) -> tuple[Any, Path]:
    import imageio_ffmpeg

    if writer is None or tmp is None:
        record = Path(record)
        tmp = record.with_name(f".{record.name}.tmp.mp4")
        h, w = view.shape[:2]
        writer = imageio_ffmpeg.write_frames(
            str(tmp),
            (w - w % 2, h - h % 2),
            fps=fps,
            codec="libx264",
            pix_fmt_out="yuv420p",
            macro_block_size=1,
            output_params=["-movflags", "+faststart", "-preset", "veryfast"],
            ffmpeg_log_level="error",
        )
        writer.send(None)
    h, w = view.shape[:2]
    writer.send(np.ascontiguousarray(view[: h - h % 2, : w - w % 2]))
    return writer, tmp
