"""Clips as files: H.264 MP4 (yuv420p, faststart), the same bytes for the same frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["encode_mp4"]


def encode_mp4(frames: np.ndarray, path: Path, fps: float = 24.0) -> None:
    """H.264 yuv420p with faststart (byte-deterministic for the same frames)."""
    import imageio_ffmpeg

    tmp = path.with_name(f".{path.name}.tmp.mp4")
    h, w = frames.shape[1:3]
    writer = imageio_ffmpeg.write_frames(
        str(tmp), (w, h), fps=fps, codec="libx264", pix_fmt_out="yuv420p", macro_block_size=1,
        output_params=["-movflags", "+faststart", "-preset", "veryfast", "-threads", "1",
                       "-fflags", "+bitexact", "-map_metadata", "-1"],
        ffmpeg_log_level="error")
    writer.send(None)
    for frame in frames:
        writer.send(np.ascontiguousarray(frame))
    writer.close()
    tmp.replace(path)
