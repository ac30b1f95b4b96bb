"""Stimuli as files: PNG stills and H.264 MP4 clips (yuv420p, faststart); the same pixels
give the same bytes."""

from __future__ import annotations

import io
import re
import subprocess
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
from PIL import Image

from emostudy.atomic import atomic_write_bytes

__all__ = ["encode_mp4", "read_frames", "read_frames_at", "video_info", "write_png", "write_y4m"]


def encode_mp4(frames: Iterable[np.ndarray], path: Path, fps: float = 24.0) -> None:
    """H.264 yuv420p with faststart (byte-deterministic for the same frames).

    A frame is H × W × 3 RGB, converted by ffmpeg, or an (H · 3/2) × W array of planar
    Y'CbCr 4:2:0 (I420, as ``Renderer.render(layout="i420")`` gives), which x264 reads as
    it is. ``frames`` may be a generator: each frame goes to the encoder as it comes, so a
    clip is never held whole, and ffmpeg encodes one frame while the next is being drawn. A
    frame may be the same array each time (it is copied into the pipe before the next)."""
    import imageio_ffmpeg

    frames = iter(frames)
    first = next(frames, None)
    if first is None:
        raise ValueError(f"{path}: no frames to encode")
    tmp = path.with_name(f".{path.name}.tmp.mp4")
    if first.ndim == 2:  # I420
        if first.shape[0] % 3 or first.shape[1] % 2:  # H = rows · 2/3 is even
            raise ValueError(
                f"{path}: an I420 frame is (H * 3/2) x W with H and W even, not {first.shape}"
            )
        (h, w), pix_fmt = (first.shape[0] * 2 // 3, first.shape[1]), "yuv420p"
    else:
        (h, w), pix_fmt = first.shape[:2], "rgb24"
    writer = imageio_ffmpeg.write_frames(
        str(tmp),
        (w, h),
        fps=fps,
        codec="libx264",
        pix_fmt_in=pix_fmt,
        pix_fmt_out="yuv420p",
        macro_block_size=1,
        # veryfast with the cheapest subpixel search: 18 % less encode time for 4 % more
        # bytes (docs/benchmarks.md).
        output_params=[
            "-movflags",
            "+faststart",
            "-preset",
            "veryfast",
            "-x264-params",
            "subme=1",
            "-threads",
            "1",
            "-fflags",
            "+bitexact",
            "-map_metadata",
            "-1",
        ],
        ffmpeg_log_level="error",
    )
    try:
        writer.send(None)
        writer.send(np.ascontiguousarray(first))
        for frame in frames:
            if frame.shape != first.shape:
                raise ValueError(
                    f"{path}: a frame of shape {frame.shape} after frames of {first.shape}"
                )
            writer.send(np.ascontiguousarray(frame))
        writer.close()
    except BaseException:
        writer.close()
        tmp.unlink(missing_ok=True)
        raise
    tmp.replace(path)


def read_frames(path: str | Path) -> tuple[np.ndarray, float]:
    """(T × H × W × 3 uint8 frames, fps) of a video file, decoded by ffmpeg."""
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(path), pix_fmt="rgb24")
    meta = reader.__next__()
    w, h = meta["size"]
    frames = [np.frombuffer(f, dtype=np.uint8).reshape(h, w, 3) for f in reader]
    if not frames:
        raise ValueError(f"{path}: no video frames")
    return np.stack(frames), float(meta["fps"])


def video_info(path: str | Path) -> tuple[int, float]:
    """(frames, fps) of a video file without decoding it: ffmpeg counts the video packets
    (one per frame in MP4 and the like) and reads the rate as ``read_frames`` does."""
    import imageio_ffmpeg

    run = subprocess.run(
        [
            imageio_ffmpeg.get_ffmpeg_exe(),
            "-hide_banner",
            "-nostdin",
            "-i",
            str(path),
            "-map",
            "0:v:0",
            "-c",
            "copy",
            "-f",
            "null",
            "-",
        ],
        capture_output=True,
        text=True,
        errors="replace",
    )
    counts = re.findall(r"frame=\s*(\d+)", run.stderr)
    streams = [
        line
        for line in run.stderr.splitlines()
        if line.lstrip().startswith("Stream ") and " Video: " in line
    ]
    if run.returncode != 0 or not counts or not streams:
        last = run.stderr.strip().splitlines()[-1:] or ["no output"]
        raise ValueError(f"{path}: not a readable video ({last[0]})")
    if int(counts[-1]) == 0:
        raise ValueError(f"{path}: no video frames")
    fps = re.findall(r" ([0-9]+\.?[0-9]*) (fps)", streams[0])
    return int(counts[-1]), float(fps[0][0]) if fps else 0.0


# More frames than this are picked from the whole decoded stream: ffmpeg's select
# expression grows with the frames and one argument may not pass 128 KiB on Linux.
_SELECT_AT_MOST = 256


def read_frames_at(path: str | Path, indices: Sequence[int]) -> np.ndarray:
    """Frames ``indices`` of a video (K × H × W × 3 uint8), counted as the video's own
    frames (no rate conversion; for a constant-rate video these are
    ``read_frames(path)[0][indices]``). Only those frames are converted and sent by ffmpeg
    (a tenth of the work for Interpolation's keyframes)."""
    import imageio_ffmpeg

    idx = np.asarray(indices, dtype=int)
    wanted = np.unique(idx)
    if len(wanted) == 0:
        raise ValueError(f"{path}: no frames asked for")
    if wanted[0] < 0:
        raise ValueError(f"{path}: frame {wanted[0]} does not exist")
    selected = len(wanted) <= _SELECT_AT_MOST
    params = ["-fps_mode", "passthrough"]
    if selected:
        params = ["-vf", "select=" + "+".join(f"eq(n\\,{i})" for i in wanted), *params]
    reader = imageio_ffmpeg.read_frames(str(path), pix_fmt="rgb24", output_params=params)
    try:
        w, h = next(reader)["size"]
    except OSError:
        raise ValueError(f"{path}: ffmpeg could not decode it") from None
    got = np.empty((len(wanted), h, w, 3), dtype=np.uint8)
    k = 0  # frames of ``wanted`` filled so far
    for n, frame in enumerate(reader):
        if k < len(wanted) and (selected or n == wanted[k]):
            got[k] = np.frombuffer(frame, dtype=np.uint8).reshape(h, w, 3)
            k += 1
    if k != len(wanted):
        raise ValueError(
            f"{path}: {k} of the {len(wanted)} frames asked for could be "
            f"decoded (the last asked for is frame {wanted[-1]})"
        )
    return got[np.searchsorted(wanted, idx)]


def write_y4m(frames: np.ndarray, path: Path, fps: float = 24.0) -> Path:
    """T × H × W × 3 uint8 frames as a raw Y4M video (yuv420p): what Chromium's fake camera
    plays (``--use-file-for-fake-video-capture``), at ``fps``."""
    import imageio_ffmpeg

    frames = np.ascontiguousarray(frames, dtype=np.uint8)
    h, w = frames.shape[1:3]
    proc = subprocess.run(
        [
            imageio_ffmpeg.get_ffmpeg_exe(),
            "-loglevel",
            "error",
            "-y",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
            "-s",
            f"{w}x{h}",
            "-r",
            f"{fps:g}",
            "-i",
            "-",
            "-pix_fmt",
            "yuv420p",
            "-f",
            "yuv4mpegpipe",
            str(path),
        ],
        input=frames.tobytes(),
        capture_output=True,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"{path}: ffmpeg could not write it: {proc.stderr.decode()[-300:]}")
    return Path(path)


def write_png(image: np.ndarray, path: Path) -> Path:
    """An H × W × 3 uint8 image as PNG (no timestamps or metadata: stable bytes)."""
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8)).save(
        buf, format="PNG", compress_level=6
    )
    return atomic_write_bytes(path, buf.getvalue())
