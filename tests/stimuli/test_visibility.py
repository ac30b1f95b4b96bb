"""Drawing only the triangles the study camera can see gives the same pictures."""

from __future__ import annotations

import numpy as np
import pytest

from stimuli_gen.characters.catalog import CHARACTER_IDS
from stimuli_gen.characters.visibility import (
    Visibility,
    _from_ranges,
    _ranges,
    find_visible,
    load_visibility,
    probe_poses,
    save_visibility,
)

pytest.importorskip("moderngl")


@pytest.fixture(scope="module")
def chars():
    from stimuli_gen.characters.assets_io import character

    return {cid: character(cid) for cid in CHARACTER_IDS}


@pytest.fixture(scope="module")
def renderers():
    from stimuli_gen.render.renderer import Renderer

    return {s: Renderer(512, samples=s) for s in (0, 4)}


def test_every_character_has_its_visible_sets(chars):
    for cid, ch in chars.items():
        vis = ch.visible
        assert vis is not None, cid
        n = len(ch.mesh.faces)
        assert vis.n_faces == n
        # About half the triangles never show; the sets are real subsets, not everything.
        assert 0.3 * n < len(vis.surface) < 0.8 * n, cid
        assert 0.2 * n < len(vis.ink) < 0.8 * n, cid


def test_culled_renders_match_full_renders_on_unseen_poses(chars, renderers):
    """Poses drawn with another seed than the stored sets were computed from, head turns
    and rig corners included, at both MSAA settings of the build."""
    worst = 0.0
    for ch in chars.values():
        poses = [*ch.key_poses.values(), *probe_poses(ch.rig, 6, 4, seed=12345)]
        for controls in poses:
            pos = ch.pose(controls)
            for r in renderers.values():
                full = r.render(pos, ch.mesh.colors, ch.mesh.faces)
                culled = r.render(pos, ch.mesh.colors, ch.mesh.faces, visible=ch.visible)
                differ = np.any(full != culled, axis=-1).mean()
                worst = max(worst, differ)
    # A few sub-pixel slivers at most (measured: under 0.01 % of the pixels).
    assert worst < 5e-4, worst


def test_a_smaller_probe_finds_a_subset_of_the_stored_sets(chars):
    ch = chars["bruno"]
    small = find_visible(ch, n_random=10, n_corners=0)  # the first of the same draws
    assert set(small.surface) <= set(ch.visible.surface)
    assert set(small.ink) <= set(ch.visible.ink)


def test_another_camera_draws_every_triangle(chars):
    from stimuli_gen.render.renderer import Renderer

    ch = chars["kip"]
    r = Renderer(128, samples=0, eye=(0.4, 0.15, 6.0))
    pos = ch.pose(ch.key_poses["surprise"])
    assert not ch.visible.matches(r.camera, len(ch.mesh.faces))
    assert np.array_equal(
        r.render(pos, ch.mesh.colors, ch.mesh.faces, visible=ch.visible),
        r.render(pos, ch.mesh.colors, ch.mesh.faces),
    )


def test_ranges_round_trip_and_file(tmp_path):
    idx = np.array([0, 1, 2, 7, 9, 10, 30])
    assert _ranges(idx) == [[0, 3], [7, 8], [9, 11], [30, 31]]
    assert np.array_equal(_from_ranges(_ranges(idx)), idx)
    vis = Visibility({"eye": [0, 0.15, 6.2], "target": [0, 0, 0], "fov": 30.0}, idx, idx[:3], 31)
    back = load_visibility(save_visibility(vis, tmp_path / "visible.json"))
    assert np.array_equal(back.surface, idx) and np.array_equal(back.ink, idx[:3])
    assert load_visibility(tmp_path / "absent.json") is None
    (tmp_path / "bad.json").write_text('{"schema": "other"}')
    with pytest.raises(ValueError, match="bad.json: schema"):
        load_visibility(tmp_path / "bad.json")
