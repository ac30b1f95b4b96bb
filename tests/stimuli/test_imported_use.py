"""An imported character in use: trained, built into stimuli, checked, shown in a session,
driven by the methods and by live."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from emostudy.cli import main
from stimuli_gen.characters.library import use_library

# No character library leaks in or out (use_library sets an environment variable).
pytestmark = pytest.mark.usefixtures("no_library_left")


def _byo_protocol(folder: Path, library: Path, secondary: str) -> Path:
    """mm23 cut to nova and one imported secondary, two emotions, with its library."""
    root = Path(__file__).resolve().parents[2]
    spec = yaml.safe_load((root / "protocols" / "mm23.yaml").read_text())
    spec["id"] = "byo_small"
    spec["factors"]["emotion"]["levels"] = ["neutral", "happiness"]
    spec["factors"]["character"]["levels"] = ["nova", secondary]
    spec["characters"] = [
        spec["characters"][0],
        {"id": secondary, "role": "secondary", "sex": "male", "actor": "01"},
    ]
    spec["trial_sets"][2]["characters"] = [secondary]
    spec["expected_trials"] = 2 + 6 + 6
    spec["character_library"] = "lib"
    (folder / "lib").symlink_to(library, target_is_directory=True)
    path = folder / "byo.yaml"
    path.write_text(yaml.safe_dump(spec, allow_unicode=True, sort_keys=False))
    return path


@pytest.mark.slow
def test_train_build_check_and_a_session_with_an_imported_secondary(heads, tmp_path, capsys):
    from apphelpers import complete

    from emostudy.manifest import load_manifest
    from emostudy.protocol import load_protocol
    from stimuli_gen.build.builder import BuildSettings, build_stimuli
    from stimuli_gen.build.check import check_stimuli
    from study_app.app import create_app

    _, library, _, _ = heads
    assert main(["train", "--character", "head41", "--library", str(library), "--small"]) == 0
    cfg = json.loads((library / "head41" / "models" / "config.json").read_text())
    assert cfg["primary"] == "nova" and cfg["files"]["adapt"] == "adapt.onnx"
    metrics = json.loads((library / "head41" / "models" / "metrics.json").read_text())
    assert metrics["matching_primary_character"]["emotion_agreement"] > 0.5
    first = {p.name: p.read_bytes() for p in (library / "head41" / "models").iterdir()}
    assert main(["train", "--character", "head41", "--library", str(library), "--small"]) == 0
    assert first == {p.name: p.read_bytes() for p in (library / "head41" / "models").iterdir()}
    capsys.readouterr()

    protocol = load_protocol(_byo_protocol(tmp_path, library, "head41"))
    assert protocol.character_library == str((tmp_path / "lib").resolve())
    out, _ = build_stimuli(
        protocol, tmp_path / "stimuli", settings=BuildSettings(size=96), log=lambda _: None
    )
    manifest = load_manifest(out, verify=True)
    mine = [e for e in manifest.stimuli if e.character == "head41"]
    assert {e.method for e in mine} == {"baseline", "interpolation", "blendshape"}
    assert len(mine) == 12
    result = check_stimuli(out, workers=1)
    read = {r["stimulus_id"]: r for r in result["stimuli"]}
    assert all(e.id in read for e in mine)
    # The same folder through the CLI, its library from the protocol.
    assert (
        main(
            [
                "stimuli",
                "check",
                "--stimuli",
                str(out),
                "--protocol",
                str(tmp_path / "byo.yaml"),
                "--workers",
                "1",
                "--json",
                str(tmp_path / "check.json"),
            ]
        )
        == 0
    )
    rows = json.loads((tmp_path / "check.json").read_text())["stimuli"]
    assert rows == result["stimuli"]
    printed = capsys.readouterr().out
    mine_read = [r for r in rows if r["character"] == "head41" and r["method"] == "blendshape"]
    hits = sum(r["answer"] == r["emotion"] for r in mine_read)
    assert f"head41          blendshape        4   {hits:3}" in printed
    # The app runs the protocol's sessions and serves the imported character's stimuli.
    app = create_app(protocol, out, instance_path=tmp_path / "instance")
    client = app.test_client()
    first, acks = complete(client)
    trials = [first.trial] + [a["next"] for a in acks if a["next"] is not None]
    assert len(trials) == 15
    for t in trials:  # every stimulus the session shows is served
        resp = client.get(t["src"])
        assert resp.status_code == 200 and len(resp.data) > 100, t["src"]
    import io

    import pandas as pd

    from study_app.export import raw_csv

    raw = pd.read_csv(io.StringIO(raw_csv(app.extensions["emostudy"].engine, protocol)))
    assert (raw["character"] == "head41").sum() == 6


def test_methods_drive_an_imported_character_whatever_its_role(heads, tmp_path):
    """Interpolation and Blendshape drive an imported character (trained) through the
    models' primary, in one call with ours."""
    from stimuli_gen.humans.performance import generate
    from stimuli_gen.methods.base import make_method
    from stimuli_gen.methods.models import Models
    from stimuli_gen.training.character import SMALL_CHARACTER, train_character

    _, library, _, _ = heads
    use_library(library)
    train_character("head43", cfg=SMALL_CHARACTER, log=lambda _: None)
    perf = generate("02", "happiness", "normal", 1, 0)
    from stimuli_gen.methods.base import Take

    take = Take(
        perf.weights,
        np.zeros((len(perf.weights), 68, 2)),
        lambda idx: np.zeros((len(idx), 64, 64), np.uint8),
        perf.fps,
    )
    out = make_method("blendshape", Models(), ["head43", "tess"]).run(take)
    assert set(out) == {"head43", "tess"}
    from stimuli_gen.characters.assets_io import character

    rig = character("head43").rig
    assert out["head43"].shape[1] == len(rig.names)
    assert np.all(out["head43"] >= rig.lower) and np.all(out["head43"] <= rig.upper)
    assert out["head43"].std(0).max() > 0.01  # it moves with the take


def test_live_drives_an_imported_character(heads):
    """`emostudy live --character ID --library DIR`: the live pipeline loads an imported
    character and its baseline drives it from one frame's weights."""
    from emostudy.errors import InputError
    from stimuli_gen.frontend.live import LivePipeline
    from stimuli_gen.humans.arkit import ARKIT_52

    with pytest.raises(InputError, match="unknown character 'head41'"):
        LivePipeline("head41", "baseline", size=64)
    use_library(heads[1])
    live = LivePipeline("head41", "baseline", size=64)
    w = np.zeros(52)
    w[ARKIT_52.index("jawOpen")] = 1.0
    controls = live.solve(np.zeros((64, 64, 3), np.uint8), w)
    assert controls[live.character.rig.names.index("JawOpen")] == pytest.approx(1.0)
