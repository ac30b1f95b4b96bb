"""The other files users hand the tools (issue 47's rule for every reader): protocols and map
files refuse YAML aliases that expand them to billions of items (or refer to themselves)
and files that are not regular; blendshape tracks have a size budget; a fuzzer mutates a real Live
Link Face capture."""

from __future__ import annotations

import os

import pytest
from conftest import FUZZ, LLF_FIXTURE, PROTOCOL, _need
from hypothesis import given
from hypothesis import strategies as st

from emostudy.errors import InputError
from emostudy.protocol import ProtocolError, load_protocol, parse_protocol

BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{c}: &{c} [{', '.join([f'*{p}'] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi", strict=True)
)


def test_protocols_refuse_yaml_aliases():
    with pytest.raises(
        ProtocolError, match=r"<protocol>:\d+: its YAML aliases expand it to more than"
    ):
        parse_protocol(BOMB)


def test_a_map_file_refuses_aliases_that_expand_or_recur(tmp_path):
    from stimuli_gen.characters.import_poses import read_map

    mp = tmp_path / "map.yaml"
    mp.write_text(BOMB)
    with pytest.raises(InputError, match=r"map.yaml:\d+: its YAML aliases expand"):
        read_map(mp)
    mp.write_text("emotions: &e {happiness: *e}\n")
    with pytest.raises(InputError, match="map.yaml:1: a YAML alias refers to itself"):
        read_map(mp)
    # A plain alias (as PyYAML writes a repeated object) is a map file like any other.
    mp.write_text("arkit: {jawOpen: &p {Smile: 1}}\nemotions: {happiness: *p}\n")
    assert read_map(mp)["emotions"] == {"happiness": {"Smile": 1}}


def test_protocols_and_tracks_are_regular_files(tmp_path):
    from stimuli_gen.humans.arkit import read_livelinkface

    os.mkfifo(tmp_path / "p.yaml")  # reading one would wait for ever
    with pytest.raises(ProtocolError, match="not a regular file"):
        load_protocol(tmp_path / "p.yaml")
    (tmp_path / "link.yaml").symlink_to(PROTOCOL)
    assert load_protocol(tmp_path / "link.yaml").id  # the user's own link is followed
    os.mkfifo(tmp_path / "t.csv")
    with pytest.raises(InputError, match="not a regular file"):
        read_livelinkface(tmp_path / "t.csv")


def test_a_track_over_its_budget_is_refused_before_reading(monkeypatch):
    from stimuli_gen.humans import arkit

    monkeypatch.setattr(arkit, "MAX_TRACK_BYTES", 1000)
    with pytest.raises(InputError, match="more than the 0 MB"):
        arkit.read_livelinkface(_need(LLF_FIXTURE))


@FUZZ
@given(data=st.data())
def test_mutated_live_link_face_captures_read_or_fail_with_a_named_error(tmp_path, data):
    """Up to four cells of the shared capture replaced by anything: it reads, or the error
    names the file; nothing else escapes."""
    from stimuli_gen.humans.arkit import read_blendshapes

    rows = [line.split(",") for line in _need(LLF_FIXTURE).read_text().splitlines()[:40]]
    for _ in range(data.draw(st.integers(1, 4))):
        r = data.draw(st.integers(0, len(rows) - 1))
        c = data.draw(st.integers(0, len(rows[r]) - 1))
        rows[r][c] = data.draw(
            st.text(alphabet=st.sampled_from("0123456789.:-e,\nNa "), max_size=10)
        )
    path = tmp_path / "take.csv"
    path.write_text("\n".join(",".join(r) for r in rows) + "\n")
    try:
        read_blendshapes(path)
    except InputError as exc:
        assert str(path) in str(exc)


def test_a_manifest_is_a_regular_file(tmp_path):
    from emostudy.manifest import load_manifest

    os.mkfifo(tmp_path / "manifest.json")
    with pytest.raises(InputError, match="manifest.json: not a regular file"):
        load_manifest(tmp_path)


def test_a_photo_of_too_many_pixels_is_refused_before_it_is_held(tmp_path):
    """A photo is held as 105 frames: its pixels are budgeted before it is decoded."""
    from PIL import Image

    from stimuli_gen.build.inputs import input_frames

    Image.new("RGB", (5000, 4000)).save(tmp_path / "big.png")
    with pytest.raises(InputError, match="5000 x 4000 pixels, more than a photo may have"):
        input_frames(tmp_path / "big.png")


def test_simulation_effects_refuse_yaml_aliases(tmp_path):
    from analysis.simulate import load_effects

    (tmp_path / "effects.yaml").write_text(BOMB)
    with pytest.raises(InputError, match=r"effects.yaml:\d+: its YAML aliases expand"):
        load_effects(tmp_path / "effects.yaml")


def test_a_library_characters_poses_refuse_yaml_aliases(tmp_path):
    """poses.yaml is the user's to edit (characters import says so): checked as theirs."""
    from stimuli_gen.characters.library import load_library_character

    d = tmp_path / "ava"
    d.mkdir()
    (d / "character.yaml").write_text("id: ava\n")
    (d / "poses.yaml").write_text(BOMB)
    (d / "landmarks.json").write_text("{}")
    with pytest.raises(InputError, match=r"poses.yaml:\d+: its YAML aliases expand"):
        load_library_character(d)
