"""The human-face classifier: converted from a network trained on real faces, run in
onnxruntime, fine-tuned on our generated faces; it must still read real people."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
from realfaces import labelled_photos, video_path

from emostudy.vocabulary import EMOTIONS
from stimuli_gen.frontend.tracker import FaceTracker, eye_centres, to68
from stimuli_gen.methods.models import Models
from stimuli_gen.methods.networks import ExpressionClassifier
from stimuli_gen.render.snapshots import face_input
from stimuli_gen.training.realface import BASE_MODEL, OnnxNet, export_onnx, finetune


def test_the_converted_file_is_the_one_its_source_notes_name():
    source = json.loads((BASE_MODEL.parent / "SOURCE.json").read_text())["files"]
    entry = source["face_expression.onnx"]
    assert hashlib.sha256(BASE_MODEL.read_bytes()).hexdigest() == entry["onnx_sha256"]
    assert entry["classes"] == list(EMOTIONS)
    assert entry["max_abs_error_vs_keras"] <= 1e-5
    assert "MIT" in (BASE_MODEL.parent / "LICENSE-fer.txt").read_text()


def test_the_torch_module_is_the_onnx_graph_and_exports_back_to_it(tmp_path):
    import torch

    x = np.random.default_rng(0).uniform(0, 255, (6, 64, 64)).astype(np.float32)
    probs, emb = ExpressionClassifier(BASE_MODEL)(x)
    assert probs.shape == (6, 7) and emb.shape == (6, 128)
    np.testing.assert_allclose(probs.sum(1), 1.0, atol=1e-5)
    net = OnnxNet().eval()
    with torch.no_grad():
        p, e, _ = net(torch.from_numpy(x))
    np.testing.assert_allclose(p.numpy(), probs, atol=1e-5)
    np.testing.assert_allclose(e.numpy(), emb, atol=1e-4)
    export_onnx(net, tmp_path / "same.onnx")
    np.testing.assert_allclose(ExpressionClassifier(tmp_path / "same.onnx")(x)[0], probs, atol=1e-6)


def test_fine_tuning_is_seeded_and_the_anchor_holds_the_weights(tmp_path):
    rng = np.random.default_rng(1)
    images = rng.integers(0, 256, (96, 64, 64)).astype(np.uint8)
    labels = rng.integers(0, 7, 96)
    a, hist_a = finetune(images, labels, seed=4, epochs=1, anchor=0.3)
    b, _ = finetune(images, labels, seed=4, epochs=1, anchor=0.3)
    export_onnx(a, tmp_path / "a.onnx")
    export_onnx(b, tmp_path / "b.onnx")
    assert (tmp_path / "a.onnx").read_bytes() == (tmp_path / "b.onnx").read_bytes()
    loose, _ = finetune(images, labels, seed=4, epochs=1, anchor=0.0)
    assert float(a.drift().detach()) < float(loose.drift().detach())
    assert len(hist_a) == 1 and np.isfinite(hist_a[0])


@pytest.fixture(scope="module")
def tracker():
    return FaceTracker()


@pytest.fixture(scope="module")
def photos(tracker):
    out = []
    for name, img, emotion in labelled_photos():
        face = tracker.find(img)
        assert face is not None, name
        out.append((name, face_input(img, to68(face.points), eye_centres(face.points)), emotion))
    return out


def test_the_face_crop_is_upright_whatever_the_roll(tracker):
    """A tilted head is cropped upright: the crop of the portrait rolled by 12 degrees is
    the crop of the portrait."""
    from stimuli_gen.frontend.samples import real_face
    from stimuli_gen.frontend.tracker import warp

    img = real_face()
    h, w = img.shape[:2]
    a = np.radians(12)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    m = np.c_[rot, np.array([w / 2, h / 2]) - rot @ np.array([w / 2, h / 2])]
    rolled = warp(img, m, max(h, w))[:h, :w]
    crops = [
        face_input(i, to68(f.points), eye_centres(f.points))
        for f, i in ((tracker.find(i), i) for i in (img, rolled))
    ]
    diff = np.abs(crops[0].astype(float) - crops[1].astype(float))
    assert np.median(diff) < 12, np.median(diff)


@pytest.mark.parametrize("which", ["converted", "fine-tuned"])
def test_real_photos_read_as_labelled(photos, which):
    """The converted network and the committed fine-tuned one read at least 4 of the 5
    labelled real photos (py-feat's four, Grace Hopper's neutral portrait) as labelled."""
    clf = ExpressionClassifier(BASE_MODEL) if which == "converted" else Models().human_classifier
    probs, _ = clf(np.stack([x for _, x, _ in photos]))
    read = [EMOTIONS[k] for k in probs.argmax(1)]
    right = [r == e for r, (_, _, e) in zip(read, photos, strict=True)]
    assert sum(right) >= 4, list(zip([n for n, _, _ in photos], read, strict=True))


@pytest.mark.slow
def test_a_real_video_reads_sad_then_happy(tracker, tmp_path):
    """py-feat's video of a woman crying, then laughing: the committed human-face
    classifier reads most half-second samples of each part as the part's emotion (our own
    classifier read 0 of them). Measured 2026-12-20: sadness 9 of 12, happiness 19 of 20,
    framed by the 478-point mesh's iris centres (the classifier for our renders: 4 and 17)."""
    from stimuli_gen.render.video import read_frames

    frames, fps = read_frames(video_path(tmp_path))
    faces, parts = [], []
    face = None
    for i, frame in enumerate(frames):
        face = tracker.step(frame, face)
        t = i / fps
        part = "sadness" if t < 6 else "happiness" if t >= 10 else None
        if i % round(fps / 2) == 0 and face is not None and part:
            faces.append(face_input(frame, to68(face.points), eye_centres(face.points)))
            parts.append(part)
    probs, _ = Models().human_classifier(np.stack(faces))
    read = np.array([EMOTIONS[k] for k in probs.argmax(1)])
    parts = np.array(parts)
    for part in ("sadness", "happiness"):
        share = float(np.mean(read[parts == part] == part))
        assert share >= 0.7, (part, share, read[parts == part])


def test_tracked_points_are_measured_as_rendered_ones():
    """The tracker's points sit elsewhere than our landmark vertices (its nose base on the
    nostril wings: 5 SD of nose width on a neutral face); study_points moves them, so a
    tracked face's features are in the trained range."""
    from stimuli_gen.frontend.registration import _actor_points, study_points

    tracked, rendered = _actor_points()
    space = Models().space("human")
    before = np.abs(space(tracked) - space(rendered)).max(axis=0)
    after = np.abs(space(np.stack([study_points(t) for t in tracked])) - space(rendered)).max(
        axis=0
    )
    assert before.max() > 3 and after.max() < 1.5, (before.round(2), after.round(2))


def test_the_temperature_makes_readings_as_sharp_as_the_characters(tmp_path):
    """The human-face classifier's softmax temperature gives its readings the target mean
    top probability, and the exported graph applies it (argmax unchanged)."""
    from stimuli_gen.training.realface import sharpness_temperature

    x = np.random.default_rng(2).uniform(0, 255, (40, 64, 64)).astype(np.float32)
    probs, _ = ExpressionClassifier(BASE_MODEL)(x)
    t = sharpness_temperature(probs, 0.95)
    export_onnx(OnnxNet(), tmp_path / "sharp.onnx", t)
    sharp, _ = ExpressionClassifier(tmp_path / "sharp.onnx")(x)
    assert sharp.max(1).mean() == pytest.approx(0.95, abs=2e-3)
    assert (sharp.argmax(1) == probs.argmax(1)).all() and t < 1


def test_tracked_features_are_mapped_onto_the_renders():
    """The stimulus actors (in no training set), smiling and sad, rendered and tracked: the
    map of the models brings the tracked points' features nearer to the landmark
    vertices' (in a smile the tracker's lip corners rise a third as far)."""
    from stimuli_gen.characters.landmarks import landmark_vertices
    from stimuli_gen.frontend.registration import study_points
    from stimuli_gen.humans.identities import identity
    from stimuli_gen.humans.performance import generate
    from stimuli_gen.render.renderer import Camera, Renderer

    models = Models()
    space, mapped = models.space("human"), models.tracked_space()
    r, cam, tracker = Renderer(512, samples=0), Camera(512), FaceTracker()
    before, after = [], []
    for aid in ("01", "02", "03", "04"):
        face = identity(aid)
        for emotion in ("happiness", "sadness", "surprise"):
            perf = generate(aid, emotion)
            targets, joints = face.shapes(perf.weights[len(perf.weights) // 2])
            pos = face.mesh.pose(targets, joints)
            points = study_points(
                to68(tracker.find(r.render(pos, face.mesh.colors, face.mesh.faces)).points)
            )
            truth = space(cam.project(pos[landmark_vertices(face.mesh)]))
            before.append(space(points) - truth)
            after.append(mapped(points) - truth)
    rms = [float(np.sqrt(np.mean(np.square(e)))) for e in (before, after)]
    assert rms[1] < 0.75 * rms[0], rms


def test_the_training_faces_are_cropped_as_a_recordings_frames():
    """The human-face classifier is fine-tuned on the crops that Interpolation later reads
    from our recordings: a HED sample's face input is ``face_input`` of the same face in a
    512² recording frame, pixel for pixel (a crop of the 64² image looked otherwise, and
    the network read our recordings' disgust as anger)."""
    from stimuli_gen.humans.identities import expression_weights, identity
    from stimuli_gen.humans.performance import Performance
    from stimuli_gen.humans.recordings import render_performance
    from stimuli_gen.render.renderer import shared_renderer
    from stimuli_gen.render.snapshots import human_snapshots

    w = np.stack(
        [
            expression_weights(e, 0.8, np.random.default_rng(k))
            for k, e in enumerate(("disgust", "happiness"))
        ]
    )
    head = np.zeros((2, 3))
    _, points, faces = human_snapshots(np.array(["01", "01"]), w, head, workers=1, faces=True)
    perf = Performance("01", "disgust", "normal", 1, w, head, 0, 30.0)
    frames, marks = render_performance(perf, shared_renderer(512, samples=0), identity("01"))
    np.testing.assert_allclose(points, marks, atol=1e-3)
    for k in range(2):
        assert np.array_equal(faces[k], face_input(frames[k], marks[k]))


@pytest.mark.slow
def test_our_recordings_are_read_by_the_rendered_classifier():
    """The stimuli's actors (01–04, in no training set) performing each emotion, three
    frames around the apex of each take, rendered and cropped as a recording's frames
    are: the classifier fine-tuned on renders reads most as performed, disgust included
    (the real-face one read our actors' disgust as anger). Measured 2026-12-20: 82 of 84,
    disgust 11 of 12; the real-face classifier: 59, disgust 3 (62 and 2 before then)."""
    from stimuli_gen.characters.catalog import ACTOR_IDS
    from stimuli_gen.humans.performance import Performance, generate
    from stimuli_gen.humans.recordings import render_performance
    from stimuli_gen.render.renderer import shared_renderer
    from stimuli_gen.render.snapshots import face_inputs

    clf = Models().rendered_human_classifier
    right = {e: 0 for e in EMOTIONS}
    for aid in ACTOR_IDS:
        for emotion in EMOTIONS:
            perf = generate(aid, emotion, "normal", 1, seed=0)
            idx = perf.apex_frame + np.array([-6, 0, 6])
            perf = Performance(
                aid, emotion, "normal", 1, perf.weights[idx], perf.head[idx], 0, perf.fps
            )
            frames, marks = render_performance(perf, shared_renderer(512, samples=0))
            probs, _ = clf(face_inputs(frames, marks, np.arange(len(idx))))
            right[emotion] += int(np.sum(probs.argmax(1) == EMOTIONS.index(emotion)))
    total = sum(right.values()) / (len(ACTOR_IDS) * len(EMOTIONS) * 3)
    assert total >= 0.9 and right["disgust"] >= 10, right
