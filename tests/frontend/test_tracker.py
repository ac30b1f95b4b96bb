"""The face-tracking front end on our rendered actors, where the true landmarks are known.

The networks are MediaPipe's (converted to ONNX, stimuli_gen/frontend/models/SOURCE.json).
Errors are normalised by the outer-eye-corner distance (NME). The 49 inner points are the
ones the paper's features use; the jaw line of our stylised heads is drawn on the head's
outline, where MediaPipe's is on the cheeks, so it is reported, not held to the same bound.
"""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from emostudy.protocol import EMOTIONS
from stimuli_gen.characters.catalog import ACTOR_IDS, prototype_weights
from stimuli_gen.characters.landmarks import SUBSET_49, landmark_vertices
from stimuli_gen.frontend.tracker import MESH_TO_68, FaceTracker, to68

pytest.importorskip("moderngl")
INNER = list(SUBSET_49)


@pytest.fixture(scope="module")
def tracker():
    return FaceTracker()


@pytest.fixture(scope="module")
def renderer():
    from stimuli_gen.render.renderer import Renderer

    return Renderer(512)


def _face(renderer, aid, weights):
    from stimuli_gen.characters.assets_io import actor

    a = actor(aid)
    pos = a.pose(weights)
    return (
        renderer.render(pos, a.mesh.colors, a.mesh.faces),
        renderer.project(pos[landmark_vertices(a.mesh)]),
    )


def _nme(points68, truth):
    return np.linalg.norm(points68 - truth, axis=1) / np.linalg.norm(truth[36] - truth[45])


def test_the_mapping_names_68_distinct_mesh_points():
    assert len(set(MESH_TO_68.tolist())) == 68 and MESH_TO_68.max() < 468


def test_landmarks_on_every_actor_and_emotion(tracker, renderer):
    inner, found = [], 0
    for aid in ACTOR_IDS:
        for e in EMOTIONS:
            img, truth = _face(renderer, aid, prototype_weights(e))
            dets = tracker.detect(img)
            assert dets and dets[0].score > 0.6, (aid, e)
            face = tracker.landmarks(img, dets[0])
            found += face.presence >= 0.5
            inner.append(_nme(to68(face.points), truth)[INNER].mean())
    assert found >= 0.9 * len(ACTOR_IDS) * len(EMOTIONS)
    # Measured: 0.09 mean, 0.13 worst over the 28 faces.
    assert np.mean(inner) < 0.12 and np.max(inner) < 0.2, inner


def test_a_tilted_face_is_cropped_upright(tracker, renderer):
    img, truth = _face(renderer, "03", prototype_weights("happiness"))
    for deg in (20, -25):
        tilted = np.asarray(
            Image.fromarray(img).rotate(deg, resample=Image.BILINEAR, fillcolor=(237, 237, 230))
        )
        c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
        d = truth - 256
        moved = np.c_[c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]] + 256
        face = tracker.find(tilted)
        assert face is not None
        assert _nme(to68(face.points), moved)[INNER].mean() < 0.12, deg


def test_sleeping_threads_find_the_same_points(tracker, renderer):
    """``spin=False`` (``live --browser``) only changes how onnxruntime's threads wait."""
    image, _ = _face(renderer, ACTOR_IDS[0], prototype_weights("happiness"))
    sleeping = FaceTracker(threads=2, spin=False)
    options = sleeping._mesh.get_session_options()
    assert options.get_session_config_entry("session.intra_op.allow_spinning") == "0"
    np.testing.assert_allclose(sleeping.find(image).points, tracker.find(image).points, atol=1e-3)


def test_no_face_in_a_blank_image(tracker):
    blank = np.full((360, 480, 3), 200, np.uint8)
    assert tracker.detect(blank) == [] and tracker.find(blank) is None


def test_video_frames_follow_the_face_and_a_lost_face_is_found_again(tracker, renderer):
    from stimuli_gen.humans.performance import generate

    perf = generate("02", "surprise")
    faces, truths = [], []
    previous = None
    for k in range(0, 60, 6):
        img, truth = _face(renderer, "02", perf.weights[k])
        if k == 30:
            img = np.full_like(img, 237)  # the face leaves the picture
        previous = tracker.step(img, previous)
        faces.append(previous)
        truths.append(truth)
    assert faces[0].detected and faces[5] is None and faces[6].detected
    followed = [f for f in faces[1:5] + faces[7:]]
    assert all(f is not None and not f.detected for f in followed)
    for f, t in zip(faces, truths, strict=True):
        if f is not None:
            assert _nme(to68(f.points), t)[INNER].mean() < 0.15
