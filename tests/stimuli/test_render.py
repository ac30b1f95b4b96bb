"""The headless toon renderer: deterministic bytes, outward faces, projection."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from stimuli_gen.characters.mesh import Joint, ellipsoid, merge, vertex_normals

pytest.importorskip("moderngl")

SCRIPT = """
import hashlib, sys
from stimuli_gen.characters.mesh import ellipsoid, merge
from stimuli_gen.render.renderer import Renderer
m = merge({"a": ellipsoid((0, 0, 0), (1, 1.2, 1)), "b": ellipsoid((0.4, 0, 0.9), (.2, .2, .2),
          color=(0.1, 0.2, 0.7))})
print(hashlib.sha256(Renderer(128).render_mesh(m).tobytes()).hexdigest())
"""


def test_same_inputs_same_bytes_across_processes():
    runs = {
        subprocess.run(
            [sys.executable, "-c", SCRIPT], capture_output=True, text=True, check=True
        ).stdout.strip()
        for _ in range(2)
    }
    assert len(runs) == 1


def test_render_shows_the_mesh_where_project_says():
    from stimuli_gen.render.renderer import Renderer

    r = Renderer(128)
    m = ellipsoid((0, 0, 0), (1, 1, 1), color=(1.0, 0.0, 0.0))
    img = r.render_mesh(m)
    assert img.shape == (128, 128, 3) and img.dtype == np.uint8
    ((cx, cy),) = r.project(np.array([[0.0, 0.0, 1.0]]))
    assert img[int(cy), int(cx), 0] > 150 and img[int(cy), int(cx), 1] < 60  # red surface
    assert tuple(img[2, 2]) == tuple(round(c * 255) for c in r.background)  # background


def test_faces_point_outward_and_joints_rotate():
    m = ellipsoid((0, 0, 0), (1, 1, 1), nu=16, nv=8)
    n = vertex_normals(m.positions, m.faces)
    assert np.all(np.sum(n * m.positions, axis=1) > 0)
    w = (m.positions[:, 1] < 0).astype(float)
    m.joints["jaw"] = Joint(np.zeros(3), np.array([1.0, 0, 0]), w)
    posed = m.pose(joint_angles={"jaw": np.pi / 2})
    moved = m.positions[:, 1] < 0
    assert np.allclose(posed[~moved], m.positions[~moved])
    assert np.allclose(
        np.linalg.norm(posed, axis=1), np.linalg.norm(m.positions, axis=1), atol=1e-5
    )
    two = merge({"a": m, "b": m})
    assert two.n_vertices == 2 * m.n_vertices and list(two.groups) == ["a", "b"]


def test_character_landmarks_follow_the_face():
    from stimuli_gen.characters.assets_io import character
    from stimuli_gen.characters.landmarks import SUBSET_49, landmark_vertices
    from stimuli_gen.render.renderer import Renderer

    ch = character("bruno")
    lm = landmark_vertices(ch.mesh)
    assert len(lm) == 68 and len(set(lm.tolist())) == 68 and len(SUBSET_49) == 49
    r = Renderer(256)
    rest = r.project(ch.pose({})[lm])
    assert rest.min() > 0 and rest.max() < 256
    assert rest[8, 1] > rest[30, 1] > rest[19, 1]  # chin below nose tip below brow
    assert rest[36, 0] < rest[45, 0]  # right eye on the image's left
    shut = r.project(ch.pose({"lids_closed": 10.0})[lm])
    assert shut[37, 1] > rest[37, 1] + 2  # the upper lid point came down
    assert np.allclose(shut[:17], rest[:17])  # the jaw line did not move


def test_png_and_mp4_bytes_are_stable(tmp_path):
    from stimuli_gen.render.video import encode_mp4, write_png

    rng = np.random.default_rng(0)
    frames = rng.integers(0, 255, (6, 32, 32, 3), dtype=np.uint8)
    a = write_png(frames[0], tmp_path / "a.png").read_bytes()
    assert a == write_png(frames[0], tmp_path / "b.png").read_bytes() and a[:4] == b"\x89PNG"
    encode_mp4(frames, tmp_path / "a.mp4")
    encode_mp4(frames, tmp_path / "b.mp4")
    assert (tmp_path / "a.mp4").read_bytes() == (tmp_path / "b.mp4").read_bytes()


def test_a_streamed_clip_is_the_same_file(tmp_path):
    """The build streams a clip's frames, drawn into one reused array, to the encoder: the
    same bytes as the frames held whole; a failed stream leaves no file behind."""
    from stimuli_gen.render.renderer import Renderer
    from stimuli_gen.render.video import encode_mp4

    m = ellipsoid((0, 0, 0), (1, 1.2, 1), color=(0.8, 0.3, 0.2))
    m.joints["turn"] = Joint(np.zeros(3), np.array([0.0, 1.0, 0.0]), np.ones(m.n_vertices))
    r = Renderer(64, samples=0)
    angles = np.linspace(0, 0.6, 5)
    held = np.stack([r.render(m.pose(joint_angles={"turn": a}), m.colors, m.faces) for a in angles])
    assert len({f.tobytes() for f in held}) == 5
    frame = np.empty((64, 64, 3), dtype=np.uint8)
    encode_mp4(held, tmp_path / "held.mp4")
    encode_mp4(
        (r.render(m.pose(joint_angles={"turn": a}), m.colors, m.faces, out=frame) for a in angles),
        tmp_path / "streamed.mp4",
    )
    assert (tmp_path / "held.mp4").read_bytes() == (tmp_path / "streamed.mp4").read_bytes()

    def failing():
        yield held[0]
        raise RuntimeError("the renderer died")

    with pytest.raises(RuntimeError, match="died"):
        encode_mp4(failing(), tmp_path / "broken.mp4")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["held.mp4", "streamed.mp4"]
    with pytest.raises(ValueError, match="no frames"):
        encode_mp4(iter(()), tmp_path / "empty.mp4")


def test_a_second_renderer_does_not_disturb_the_first():
    """A build worker holds one renderer for clips and one for stills."""
    from stimuli_gen.render.renderer import Renderer

    m = ellipsoid((0, 0, 0), (1, 1.2, 1), color=(0.2, 0.6, 0.3))
    first = Renderer(96, samples=0)
    before = first.render_mesh(m)
    second = Renderer(96, samples=4)
    assert np.array_equal(first.render_mesh(m), before)
    second.render_mesh(m)
    assert np.array_equal(first.render_mesh(m), before)


def test_frames_at_are_the_decoded_frames(tmp_path, monkeypatch):
    """Interpolation's keyframes are decoded alone: the same pixels as the whole video's
    frames, in the order asked, repeats included; what a video lacks is an error."""
    from stimuli_gen.render import video
    from stimuli_gen.render.video import encode_mp4, read_frames, read_frames_at, video_info

    rng = np.random.default_rng(1)
    frames = rng.integers(0, 255, (30, 48, 64, 3), dtype=np.uint8)
    path = tmp_path / "clip.mp4"
    encode_mp4(frames, path, fps=30.0)
    decoded, fps = read_frames(path)
    assert video_info(path) == (len(decoded), fps) == (30, 30.0)
    idx = [29, 3, 3, 0, 17]
    assert np.array_equal(read_frames_at(path, idx), decoded[idx])
    with pytest.raises(ValueError, match=r"clip\.mp4: 1 of the 2 frames.*frame 30"):
        read_frames_at(path, [2, 30])
    # Many frames are picked from the whole stream instead (no giant select expression).
    monkeypatch.setattr(video, "_SELECT_AT_MOST", 2)
    assert np.array_equal(read_frames_at(path, idx), decoded[idx])
    with pytest.raises(ValueError, match=r"2 of the 3 frames.*frame 30"):
        read_frames_at(path, [2, 5, 30])
    (tmp_path / "notes.mp4").write_text("not a video\n")
    for bad in (
        lambda: video_info(tmp_path / "notes.mp4"),
        lambda: read_frames_at(tmp_path / "notes.mp4", [0]),
    ):
        with pytest.raises(ValueError, match="notes.mp4"):
            bad()


def test_render_into_any_array():
    """The readback fills a contiguous ``out`` channel by channel, any other with one
    copy: the same image either way."""
    from stimuli_gen.render.renderer import Renderer

    m = ellipsoid((0, 0, 0), (1, 1.2, 1), color=(0.8, 0.3, 0.2))
    r = Renderer(64, samples=0)
    image = r.render_mesh(m)
    assert image.flags.c_contiguous and len(np.unique(image.reshape(-1, 3), axis=0)) > 3
    strided = np.zeros((64, 64, 4), dtype=np.uint8)[:, :, :3]
    r.render(m.pose(), m.colors, m.faces, out=strided)
    assert np.array_equal(strided, image)
    upright = r._rgba[::-1, :, :3]  # the GL rows bottom first, RGBA
    assert np.array_equal(upright, image)


def _ffmpeg_i420(rgb: np.ndarray) -> np.ndarray:
    """ffmpeg's own conversion of an RGB frame to I420 (what the encoder got before)."""
    import imageio_ffmpeg

    h, w = rgb.shape[:2]
    run = subprocess.run(
        [
            imageio_ffmpeg.get_ffmpeg_exe(),
            "-v",
            "error",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
            "-s",
            f"{w}x{h}",
            "-i",
            "-",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "yuv420p",
            "-",
        ],
        input=rgb.tobytes(),
        capture_output=True,
        check=True,
    )
    return np.frombuffer(run.stdout, np.uint8).reshape(h * 3 // 2, w)


def test_an_i420_frame_has_the_colours_ffmpeg_would_give():
    """Clips are drawn as Y'CbCr 4:2:0 for the encoder (upside down, so that GL's rows
    read top first): Y' within one level of ffmpeg's conversion of the RGB render, chroma
    within a few (a 2 x 2 mean against swscale's filter), and the RGB renders before and
    after are unchanged, bit for bit."""
    from stimuli_gen.characters.assets_io import character
    from stimuli_gen.render.renderer import Renderer

    ch = character("nova")
    x = ch.rig.vector({}) + np.random.default_rng(3).uniform(0, 0.5, len(ch.rig.names))
    r = Renderer(128, samples=0)
    rgb = ch.render(r, x).copy()
    i420 = ch.render(r, x, layout="i420")
    assert i420.shape == (192, 128) and i420.dtype == np.uint8
    assert np.array_equal(ch.render(r, x), rgb)
    d = i420.astype(int) - _ffmpeg_i420(rgb)
    assert np.abs(d[:128]).max() <= 1 and np.abs(d[:128]).mean() < 0.1  # Y'
    assert np.abs(d[128:]).max() <= 8 and np.abs(d[128:]).mean() < 1.0  # Cb, Cr
    background = np.full((2, 2, 3), np.round(np.array(r.background) * 255), np.uint8)
    assert abs(int(i420[0, 0]) - int(_ffmpeg_i420(background)[0, 0])) <= 1
    with pytest.raises(ValueError, match="layout must be one of"):
        ch.render(r, x, layout="yuv444")
    with pytest.raises(ValueError, match="even size"):
        ch.render(Renderer(63, samples=0), x, layout="i420")
    with pytest.raises(ValueError, match="no MSAA"):
        ch.render(Renderer(64, samples=4), x, layout="i420")
    with pytest.raises(ValueError, match="contiguous 192 x 128"):
        ch.render(r, x, out=np.empty((192, 256), np.uint8)[:, ::2], layout="i420")


def test_an_i420_clip_decodes_as_its_rgb_clip_does(tmp_path):
    """encode_mp4 takes I420 frames as they are: the clip decodes to nearly the pixels of
    the same clip encoded from RGB; a frame of another shape is an error naming the file."""
    from stimuli_gen.render.renderer import Renderer
    from stimuli_gen.render.video import encode_mp4, read_frames

    m = ellipsoid((0, 0, 0), (1, 1.2, 1), color=(0.8, 0.3, 0.2))
    m.joints["turn"] = Joint(np.zeros(3), np.array([0.0, 1.0, 0.0]), np.ones(m.n_vertices))
    r = Renderer(64, samples=0)
    poses = [m.pose(joint_angles={"turn": a}) for a in np.linspace(0, 0.6, 5)]
    encode_mp4([r.render(p, m.colors, m.faces) for p in poses], tmp_path / "rgb.mp4")
    encode_mp4(
        [r.render(p, m.colors, m.faces, layout="i420").copy() for p in poses], tmp_path / "i420.mp4"
    )
    a, _ = read_frames(tmp_path / "rgb.mp4")
    b, fps = read_frames(tmp_path / "i420.mp4")
    assert a.shape == b.shape == (5, 64, 64, 3) and fps == 24.0
    assert np.abs(a.astype(int) - b).mean() < 1.5
    with pytest.raises(ValueError, match=r"bad\.mp4: a frame of shape \(64, 64, 3\)"):
        encode_mp4(
            [
                r.render(poses[0], m.colors, m.faces, layout="i420"),
                r.render(poses[0], m.colors, m.faces),
            ],
            tmp_path / "bad.mp4",
        )
    with pytest.raises(ValueError, match=r"odd\.mp4: an I420 frame"):
        encode_mp4([np.zeros((95, 64), np.uint8)], tmp_path / "odd.mp4")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["i420.mp4", "rgb.mp4"]
    # A height that is even but not a multiple of 4 (6 rows: 9 rows of I420) is taken.
    encode_mp4([np.full((9, 8), 128, np.uint8)] * 3, tmp_path / "six.mp4")
    assert read_frames(tmp_path / "six.mp4")[0].shape == (3, 6, 8, 3)


def test_pose_has_the_bits_of_one_shape_at_a_time():
    """Posing adds the targets in one unbuffered add and blends the joints in place; the
    result is bit for bit the plain sum, one target, then one joint, at a time, as the
    committed models were trained on."""
    from stimuli_gen.characters.assets_io import character
    from stimuli_gen.characters.mesh import rotation

    ch = character("kip")  # has correctives: float64 weights too
    m = ch.mesh
    rng = np.random.default_rng(11)
    for k in range(12):
        x = ch.rig.vector({}) + rng.uniform(-0.3, 0.9, len(ch.rig.names)) * (k % 4 != 0)
        tw, ja = ch.rig.evaluate(x)
        p = m.positions.astype(np.float64)
        for name, t in m.targets.items():
            if tw.get(name):
                p += tw[name] * t
        for name, j in m.joints.items():
            if ja.get(name):
                moved = (p - j.origin) @ rotation(j.axis, ja[name]).T + j.origin
                p = p + j.weights[:, None] * (moved - p)
        assert np.array_equal(m.pose(tw, ja), p.astype(np.float32)), k
