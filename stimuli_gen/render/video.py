"""Stimuli as files: PNG stills and H.264 MP4 clips (yuv420p, faststart); the same pixels
give the same bytes."""

from __future__ import annotations

import io
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from PIL import Image

from emostudy.atomic import atomic_write_bytes

__all__ = ["encode_mp4", "read_frames", "write_png"]


def encode_mp4(frames: Iterable[np.ndarray], path: Path, fps: float = 24.0) -> None:
    """H.264 yuv420p with faststart (byte-deterministic for the same frames).

    ``frames`` may be a generator: each frame goes to the encoder as it comes, so a clip is
    never held whole, and ffmpeg encodes one frame while the next is being drawn. A frame
    may be the same array each time (it is copied into the pipe before the next)."""
    import imageio_ffmpeg

    frames = iter(frames)
    first = next(frames, None)
    if first is None:
        raise ValueError(f"{path}: no frames to encode")
    tmp = path.with_name(f".{path.name}.tmp.mp4")
    h, w = first.shape[:2]
    writer = imageio_ffmpeg.write_frames(
        str(tmp), (w, h), fps=fps, codec="libx264", pix_fmt_out="yuv420p", macro_block_size=1,
        # veryfast with the cheapest subpixel search: 18 % less encode time for 4 % more
        # bytes (docs/benchmarks.md).
        output_params=["-movflags", "+faststart", "-preset", "veryfast", "-x264-params",
                       "subme=1", "-threads", "1", "-fflags", "+bitexact", "-map_metadata",
                       "-1"],
        ffmpeg_log_level="error")
    try:
        writer.send(None)
        writer.send(np.ascontiguousarray(first))
        for frame in frames:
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


def write_png(image: np.ndarray, path: Path) -> Path:
    """An H × W × 3 uint8 image as PNG (no timestamps or metadata: stable bytes)."""
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8)).save(buf, format="PNG",
                                                                      compress_level=6)
    return atomic_write_bytes(path, buf.getvalue())
