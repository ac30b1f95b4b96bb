"""The Faceware-style baseline: linear in the ARKit weights, exact on setup poses, clamped."""

from __future__ import annotations

import numpy as np
import pytest

from stimuli_gen.characters.assets_io import character
from stimuli_gen.humans.arkit import ARKIT_52
from stimuli_gen.humans.performance import generate
from stimuli_gen.methods.baseline import CorrespondenceMap


@pytest.fixture(scope="module")
def bruno():
    return character("bruno")


def test_each_setup_shape_gives_its_setup_pose(bruno):
    m = CorrespondenceMap(bruno.rig).fit(bruno.arkit_poses)
    for k, name in enumerate(ARKIT_52):
        w = np.zeros(52)
        w[k] = 1.0
        assert np.allclose(m.transform(w), bruno.rig.vector(bruno.arkit_poses[name]))
    assert np.allclose(m.transform(np.zeros(52)), 0)


def test_linear_then_clamped(bruno):
    m = CorrespondenceMap(bruno.rig).fit(bruno.arkit_poses)
    a, b = np.zeros(52), np.zeros(52)
    a[ARKIT_52.index("mouthSmileLeft")] = 0.3
    b[ARKIT_52.index("browDownLeft")] = 0.4
    assert np.allclose(m.transform(a + b), m.transform(a) + m.transform(b))
    big = np.ones(52)
    out = m.transform(big)
    assert np.all(out <= bruno.rig.upper) and np.all(out >= bruno.rig.lower)


def test_whole_performance(bruno):
    perf = generate("01", "anger", "strong")
    controls = CorrespondenceMap(bruno.rig).fit(bruno.arkit_poses).transform(perf.weights)
    assert controls.shape == (105, len(bruno.rig.names))
    brows = controls[:, bruno.rig.names.index("brows_down")]
    assert brows[perf.apex_frame] > 5 > brows[0]
    with pytest.raises(ValueError, match="52 ARKit"):
        CorrespondenceMap(bruno.rig).fit({}).transform(np.zeros(51))
