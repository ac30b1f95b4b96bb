"""The geometric features and the two-step filter of the Interpolation solution."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import jensenshannon

from stimuli_gen.characters.assets_io import actor
from stimuli_gen.characters.catalog import prototype_weights
from stimuli_gen.characters.landmarks import landmark_vertices
from stimuli_gen.methods.features import FEATURE_NAMES, geometric_features, register_affine
from stimuli_gen.render.renderer import Renderer
from stimuli_gen.training.matching import combined_match, js_divergence, two_step_match


def test_js_divergence_matches_scipy():
    rng = np.random.default_rng(1)
    p, q = rng.dirichlet(np.ones(7), 50), rng.dirichlet(np.ones(7), 50)
    assert np.allclose(js_divergence(p, q), jensenshannon(p, q, axis=1) ** 2)
    assert js_divergence(p[0], p[0]) == pytest.approx(0, abs=1e-12)


def test_two_step_filter_against_brute_force():
    rng = np.random.default_rng(2)
    cand_p, cand_g = rng.dirichlet(np.ones(7) * 0.5, 400), rng.normal(size=(400, 9))
    q_p, q_g = rng.dirichlet(np.ones(7) * 0.5, 25), rng.normal(size=(25, 9))
    got = two_step_match(q_p, q_g, cand_p, cand_g, k=30)
    for i in range(25):
        js = [js_divergence(q_p[i], c) for c in cand_p]
        order = sorted(range(400), key=lambda j: (js[j], j))[:30]
        best = min(order, key=lambda j: (np.sum((cand_g[j] - q_g[i]) ** 2), order.index(j)))
        assert got[i] == best
    # With k = N the filter is pure geometry; with k = 1 pure emotion.
    assert np.array_equal(
        two_step_match(q_p, q_g, cand_p, cand_g, k=400),
        np.argmin(np.linalg.norm(cand_g[None] - q_g[:, None], axis=2), 1),
    )
    assert np.array_equal(
        two_step_match(q_p, q_g, cand_p, cand_g, k=1),
        np.argmin(js_divergence(q_p[:, None], cand_p[None]), 1),
    )
    assert combined_match(q_p, q_g, cand_p, cand_g).shape == (25,)


def test_features_ignore_pose_and_scale_and_see_expressions():
    a = actor("02")
    lm = landmark_vertices(a.mesh)
    r = Renderer(256)

    def points(emotion, yaw=0.0):
        t, j = a.shapes(prototype_weights(emotion))
        j["headRoll"] = yaw
        return r.project(a.mesh.pose(t, j)[lm])

    ref = points("neutral")
    neutral = geometric_features(ref, ref)
    shifted = geometric_features(ref * 1.7 + [30, -12], ref)
    assert np.allclose(neutral, shifted) and len(neutral) == len(FEATURE_NAMES)
    assert np.allclose(register_affine(ref * 2 + 5, ref), ref)
    f = dict(zip(FEATURE_NAMES, geometric_features(points("happiness"), ref), strict=True))
    n = dict(zip(FEATURE_NAMES, neutral, strict=True))
    assert f["mouth_width"] > n["mouth_width"]
    assert f["right_lip_height"] > n["right_lip_height"]
    s = dict(zip(FEATURE_NAMES, geometric_features(points("surprise"), ref), strict=True))
    assert s["closed_mouth_height"] > n["closed_mouth_height"] + 0.05
    assert s["left_brow_height"] > n["left_brow_height"]
    rolled = geometric_features(points("surprise", yaw=0.12), ref)
    assert np.allclose(rolled, list(s.values()), atol=0.03)  # a head roll barely matters
