"""The front end on a real face and on our actors: registration, blendshapes, the
dropped-face policy, and ``stimuli build --input`` on a real-face video.

The real face is the official US Navy portrait of Grace Hopper (public domain), which
ships inside matplotlib (``stimuli_gen.frontend.samples``). Its "video" is the photograph under a
slow camera move (zoom, pan, a few degrees of roll): real skin, hair and glasses, moving in
the frame, not a real performance.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from apphelpers import write_small_protocol
from PIL import Image

from emostudy.manifest import load_manifest, missing_for_protocol, needed_stimuli
from emostudy.protocol import load_protocol
from stimuli_gen.frontend.registration import mean_frontal_face, register
from stimuli_gen.frontend.samples import real_face, real_face_clip
from stimuli_gen.frontend.takes import _fill_gaps, track_frames
from stimuli_gen.frontend.tracker import FaceTracker, eye_centres, to68
from stimuli_gen.humans.arkit import ARKIT_52 as ARKIT

pytest.importorskip("moderngl")


@pytest.fixture(scope="module")
def tracker():
    return FaceTracker()


def test_a_real_face_is_found_and_its_points_are_in_place(tracker):
    img = real_face()
    (det,) = tracker.detect(img)
    assert det.score > 0.8
    face = tracker.landmarks(img, det)
    assert face.presence > 0.9
    p = to68(face.points)
    x0, y0, x1, y1 = det.box
    assert ((p[17:, 0] > x0) & (p[17:, 0] < x1) & (p[17:, 1] > y0 - 20) & (p[17:, 1] < y1)).all()
    # The subject's right eye is on the image's left; brows above eyes above nose tip
    # above mouth above chin.
    assert p[36:42, 0].mean() < p[42:48, 0].mean()
    assert p[17:27, 1].mean() < p[36:48, 1].mean() < p[30, 1] < p[48:60, 1].mean() < p[8, 1]
    # Registered, the face lands on the mean frontal face.
    _, q = register(img, p)
    mean = mean_frontal_face()
    iod = np.linalg.norm(mean[36] - mean[45])
    assert (
        np.linalg.norm(q[[36, 45, 30, 48, 54]] - mean[[36, 45, 30, 48, 54]], axis=1).max()
        < 0.35 * iod
    )


def _weights(names, row):
    return {n: float(row[ARKIT.index(n)]) for n in names}


def test_the_blendshape_network_reads_real_faces():
    """MediaPipe's network on py-feat's labelled real photos and Grace Hopper's portrait:
    the smile where the person smiles, the open jaw and raised brows where she is surprised,
    neither on a neutral face."""
    from realfaces import labelled_photos

    from stimuli_gen.frontend.blendshapes import FaceBlendshapes

    tracker, net = FaceTracker(), FaceBlendshapes()
    read = {e: net(tracker.find(img).points) for _, img, e in labelled_photos()}
    smile = ("mouthSmileLeft", "mouthSmileRight")
    assert min(_weights(smile, read["happiness"]).values()) > 0.5
    assert max(_weights(smile, read["neutral"]).values()) < 0.2
    surprise = _weights(("jawOpen", "browInnerUp"), read["surprise"])
    assert min(surprise.values()) > 0.3, surprise
    assert max(_weights(("jawOpen", "browInnerUp"), read["neutral"]).values()) < 0.2
    assert min(_weights(("browDownLeft", "browDownRight"), read["anger"]).values()) > max(
        _weights(("browDownLeft", "browDownRight"), read["happiness"]).values()
    )
    for w in read.values():
        assert w.shape == (52,) and w[ARKIT.index("tongueOut")] == 0.0


def test_the_blendshape_network_ignores_where_the_face_is_and_its_size(tracker):
    from stimuli_gen.frontend.blendshapes import FaceBlendshapes

    net = FaceBlendshapes()
    pts = tracker.find(real_face()).points
    moved = pts.copy()
    moved[:, :2] = moved[:, :2] * 0.5 + np.array([40.0, -25.0])
    np.testing.assert_allclose(net(moved), net(pts), atol=1e-4)
    both = net(np.stack([pts, moved]))
    assert both.shape == (2, 52)
    with pytest.raises(ValueError, match="478"):
        net(pts[:468])


def test_the_blendshape_network_reads_our_actors_smile(tracker):
    """Renders of two stimulus actors, neutral and with the happiness prototype's smile:
    the network reads the smile on our faces too (the tracked-features map needs them)."""
    from stimuli_gen.frontend.blendshapes import FaceBlendshapes
    from stimuli_gen.frontend.tracked_renders import tracked_set

    smile = np.zeros((2, 52))
    smile[:, [ARKIT.index("mouthSmileLeft"), ARKIT.index("mouthSmileRight")]] = 0.8
    ids = np.array(["01", "02", "01", "02"])
    points = tracked_set(ids, np.r_[np.zeros((2, 52)), smile], np.zeros((4, 3)), workers=1)
    assert not np.isnan(points).any()
    w = FaceBlendshapes()(points)
    s = w[:, [ARKIT.index("mouthSmileLeft"), ARKIT.index("mouthSmileRight")]].mean(1)
    assert (s[2:] > s[:2] + 0.3).all(), s


def test_a_real_face_with_open_eyes_does_not_blink(tracker):
    """Grace Hopper's eyes are open in every frame of the clip: no blink; the camera's
    zoom, pan and roll make no expression."""
    from stimuli_gen.humans.arkit import ARKIT_52

    tracked = track_frames(real_face_clip(20), 30.0, tracker=tracker)
    blinks = tracked.weights[:, [ARKIT_52.index("eyeBlinkLeft"), ARKIT_52.index("eyeBlinkRight")]]
    assert blinks.max() < 0.5
    assert tracked.weights.mean() < 0.1


def test_dropped_faces_hold_then_fade_to_neutral():
    w = np.full(52, 0.8)
    m = np.ones((68, 2))
    weights = [w, None, None, None, None, w]
    marks = [m, None, None, None, None, m * 2]
    out_w, out_m = _fill_gaps(weights, marks, fps=10.0, hold_s=0.2, fade_s=0.2)
    assert np.allclose(out_w[1:3, 0], 0.8)  # held for 0.2 s
    assert np.allclose(out_w[3, 0], 0.4) and np.allclose(out_w[4, 0], 0.0)  # then faded
    assert np.array_equal(out_m[4], m) and np.array_equal(out_m[5], m * 2)
    # Before the first face: neutral weights at the first face's place.
    out_w, out_m = _fill_gaps([None, w], [None, m], 10.0, 0.2, 0.2)
    assert np.allclose(out_w[0], 0) and np.array_equal(out_m[0], m)


def test_a_real_face_video_is_followed_and_gaps_are_recorded(tracker):
    frames = real_face_clip(12)
    frames[5:7] = 128  # the face leaves the picture
    tracked = track_frames(frames, fps=30.0, tracker=tracker)
    assert tracked.found.tolist() == [True] * 5 + [False] * 2 + [True] * 5
    assert tracked.weights.shape == (12, 52) and tracked.landmarks.shape == (12, 68, 2)
    # The two lost frames (within the 0.5 s hold) keep the last face seen, then it is back.
    np.testing.assert_array_equal(tracked.weights[5:7], tracked.weights[[4, 4]])
    np.testing.assert_array_equal(tracked.landmarks[5:7], tracked.landmarks[[4, 4]])
    np.testing.assert_array_equal(tracked.eyes[5:7], tracked.eyes[[4, 4]])
    # The iris centres lie inside each eye's contour, the subject's right eye first.
    for k, eye in ((0, slice(36, 42)), (1, slice(42, 48))):
        lo, hi = tracked.landmarks[0, eye].min(0), tracked.landmarks[0, eye].max(0)
        assert (tracked.eyes[0, k] > lo).all() and (tracked.eyes[0, k] < hi).all()
    assert (
        not np.array_equal(tracked.landmarks[7], tracked.landmarks[4])
        or np.abs(frames[7].astype(int) - frames[4]).max() == 0
    )
    with pytest.raises(ValueError, match="no face"):
        track_frames(np.full((3, 64, 64, 3), 128, np.uint8), 30.0, tracker=tracker)


def test_stimuli_build_input_on_real_faces(tmp_path):
    """The takes as a real-face video, a real-face photo, and a real iPhone's Live Link
    Face CSV alone (../shared/fixtures), each under its RAVDESS name."""
    import shutil

    from conftest import SHARED, _need

    from stimuli_gen.build.builder import BuildSettings, build_stimuli
    from stimuli_gen.humans.ravdess import ravdess_name
    from stimuli_gen.render.video import encode_mp4

    csv = _need(SHARED / "fixtures" / "livelinkface" / "MySlate_3_Jason_Millers_iPhone.csv")
    protocol = load_protocol(write_small_protocol(tmp_path))
    clip = real_face_clip(30)
    folder = tmp_path / "real"
    takes = sorted({(t.actor, t.emotion) for t in needed_stimuli(protocol)})
    kinds = {}
    for k, (actor, emotion) in enumerate(takes):
        d = folder / f"Actor_{actor}"
        d.mkdir(parents=True, exist_ok=True)
        stem = d / ravdess_name("video", "speech", emotion, "normal", 2, 1, actor)
        kind = ("video", "photo", "csv")[k % 3]
        if kind == "video":
            encode_mp4(clip, stem.with_suffix(".mp4"), fps=30.0)
        elif kind == "photo":  # an odd size, as photos come
            Image.fromarray(real_face()[:-1, :-1]).save(stem.with_suffix(".png"))
        else:
            shutil.copy(csv, stem.with_suffix(".csv"))
        kinds[stem.name] = kind
    assert set(kinds.values()) == {"video", "photo", "csv"}
    settings = BuildSettings(size=96, track=True)
    out, reused = build_stimuli(
        protocol, tmp_path / "stimuli", performances=folder, settings=settings, log=lambda _: None
    )
    assert not reused
    m = load_manifest(out, verify=True)
    assert missing_for_protocol(m, protocol) == []
    human = {
        s.actor + s.emotion: s for s in m.stimuli if s.character == "human" and s.kind == "video"
    }
    assert {(s.width, s.height) for s in human.values()} <= {(512, 600), (510, 598), (512, 512)}
    tracking = json.loads((out / "tracking.json").read_text())["recordings"]
    for name, row in tracking.items():
        stem = name.rsplit(".", 1)[0]
        assert row["frames_without_face"] == [], name
        # a photo is held 3.5 s; the CSV (an iPhone's 60 fps capture, 328 rows) is read at 30
        assert row["frames"] == {"video": 30, "photo": 105, "csv": 164}[kinds[stem]]
    # The same inputs again: the set is reused.
    _, reused = build_stimuli(
        protocol, tmp_path / "stimuli", performances=folder, settings=settings, log=lambda _: None
    )
    assert reused


def test_front_end_and_classifier_recognise_the_actors_emotions(tracker):
    """Renders of the stimulus actors (other poses than training's) through the tracker,
    framed by its points and iris centres, into the human-face classifier; beside the same
    renders framed by their landmark vertices. Measured 2026-12-15 with the 478-point mesh:
    67 % against 81 % (42 faces; 74 % framed by the mesh's eye contours)."""
    from stimuli_gen.characters.catalog import ACTOR_IDS
    from stimuli_gen.characters.landmarks import landmark_vertices
    from stimuli_gen.humans.identities import hed_samples, identity
    from stimuli_gen.methods.models import Models
    from stimuli_gen.render.renderer import Camera, Renderer
    from stimuli_gen.render.snapshots import face_input

    r, cam = Renderer(512), Camera(512)
    s = hed_samples(6, ACTOR_IDS, seed=4242)
    tracked, rendered, labels = [], [], []
    for aid, w, head, label in zip(s.identity, s.weights, s.head, s.labels, strict=True):
        a = identity(aid)
        targets, joints = a.shapes(w)
        joints.update(headYaw=head[0], headPitch=head[1], headRoll=head[2])
        pos = a.mesh.pose(targets, joints)
        img = r.render(pos, a.mesh.colors, a.mesh.faces)
        face = tracker.find(img)
        if face is None:
            continue
        tracked.append(face_input(img, to68(face.points), eye_centres(face.points)))
        rendered.append(face_input(img, cam.project(pos[landmark_vertices(a.mesh)])))
        labels.append(label)
    assert len(labels) >= 0.9 * len(s)
    clf = Models().human_classifier
    acc = {
        k: float((clf(np.stack(x))[0].argmax(1) == np.array(labels)).mean())
        for k, x in (("tracked", tracked), ("rendered", rendered))
    }
    assert acc["tracked"] > 0.6 and acc["tracked"] > acc["rendered"] - 0.15, acc


def test_build_input_names_a_missing_video(tmp_path):
    import subprocess
    import sys

    protocol = write_small_protocol(tmp_path)
    (tmp_path / "real" / "Actor_02").mkdir(parents=True)
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "emostudy",
            "stimuli",
            "build",
            "--protocol",
            str(protocol),
            "--out",
            str(tmp_path / "out"),
            "--input",
            str(tmp_path / "real"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=Path(__file__).resolve().parents[2],
    )
    assert run.returncode == 2 and ".mp4" in run.stderr, run.stderr
    assert not (tmp_path / "out").exists()
