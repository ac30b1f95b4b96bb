"""Our characters and exported clips are standard glTF: three.js (npm, in headless Chromium)
loads each .glb as a skinned mesh whose morph targets and jaw change the pixels where they
should, and plays the clips; Blender's importer plays them to our own poses."""

from __future__ import annotations

import functools
import http.server
import os
import threading
from pathlib import Path

import pytest
from conftest import launch_chromium, need_chromium

from stimuli_gen.characters.assets_io import BUILT
from stimuli_gen.characters.catalog import CHARACTER_IDS

ROOT = Path(__file__).resolve().parents[2]
THREE = ROOT / ".tools" / "node_modules" / "three"
PAGE = Path(__file__).parent / "web" / "three_check.html"


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args) -> None:
        pass


class _Site(str):
    root: Path


@pytest.fixture
def site(tmp_path):
    """127.0.0.1 (a URL whose ``root`` is the folder served): the page, three.js and our
    four .glb files."""
    if not (THREE / "build" / "three.module.js").is_file():
        msg = "three.js is not installed (make tools)"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)
    (tmp_path / "index.html").write_bytes(PAGE.read_bytes())
    (tmp_path / "three").symlink_to(THREE, target_is_directory=True)
    for cid in CHARACTER_IDS:
        (tmp_path / f"{cid}.glb").symlink_to(BUILT / "characters" / cid / f"{cid}.glb")
    handler = functools.partial(_Quiet, directory=str(tmp_path))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    url = _Site(f"http://127.0.0.1:{server.server_address[1]}")
    url.root = tmp_path
    try:
        yield url
    finally:
        server.shutdown()
        server.server_close()


@pytest.mark.browser
def test_three_js_loads_our_characters_and_animates_a_target_and_the_jaw(site, tmp_path):
    need_chromium()
    from playwright.sync_api import sync_playwright

    cases = [
        {"url": f"/{cid}.glb", "target": "smile_L", "jaw": "jaw", "angle": 0.3}
        for cid in CHARACTER_IDS
    ]
    with sync_playwright() as pw:
        # Software WebGL (SwiftShader): the machine has no GPU.
        ctx = launch_chromium(pw, tmp_path / "profile", ("--enable-unsafe-swiftshader",))
        try:
            page = ctx.new_page()
            errors = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(f"{site}/index.html")
            page.wait_for_function("window.ready === true", timeout=30_000)
            result = page.evaluate("cases => window.runChecks(cases)", cases)
        finally:
            ctx.close()
    assert not errors, errors
    for case in cases:
        r = result[case["url"]]
        assert r["skinned"] and {"head", "jaw", "eye_L", "eye_R"} <= set(r["bones"]), r
        assert r["targets"] > 20 and r["drawn"] > 256 * 256 * 0.15, r
        # A smile moves the mouth: pixels change, below the middle of the frame.
        assert r["morph"]["pixels"] > 30 and r["morph"]["mean_row"] > 128, r
        # The jaw opens: more pixels change, lower still; setting it back restores the rest.
        assert r["jaw"]["pixels"] > 100 and r["jaw"]["mean_row"] > 150, r
        assert r["back_to_rest"]["pixels"] == 0, r


@pytest.mark.browser
def test_exported_clips_play_in_three_js(site, tmp_path):
    """A clip of ``stimuli export-animation`` (smile and jaw opening over 2 s) plays in an
    AnimationMixer: the face moves, and a clip that holds still does not."""
    import numpy as np

    from stimuli_gen.build.export import _clips
    from stimuli_gen.characters.assets_io import character
    from stimuli_gen.characters.gltf_write import save_glb

    need_chromium()
    from playwright.sync_api import sync_playwright

    ch = character("nova")
    times = np.arange(49) / 24.0
    moving = np.zeros((49, len(ch.rig.names)))
    ramp = np.linspace(0, 1, 49)
    moving[:, ch.rig.names.index("smile_L")] = moving[:, ch.rig.names.index("smile_R")] = ramp
    moving[:, ch.rig.names.index("jaw_open")] = ramp
    still = np.zeros_like(moving)
    save_glb(
        ch.mesh,
        Path(site.root) / "clips.glb",
        "nova",
        extend=_clips(ch, [("moving", times, moving), ("still", times, still)]),
    )
    with sync_playwright() as pw:
        ctx = launch_chromium(pw, tmp_path / "profile", ("--enable-unsafe-swiftshader",))
        try:
            page = ctx.new_page()
            page.goto(f"{site}/index.html")
            page.wait_for_function("window.ready === true", timeout=30_000)
            result = page.evaluate("a => window.playClips(a[0], a[1])", ["/clips.glb", 2.0])
        finally:
            ctx.close()
    assert set(result) == {"moving", "still"}
    assert abs(result["moving"]["duration"] - 2.0) < 1e-6
    assert any(t.endswith(".morphTargetInfluences") for t in result["moving"]["tracks"])
    assert any(
        t.startswith("jaw.") and t.endswith(".quaternion") for t in result["moving"]["tracks"]
    )
    assert result["moving"]["change"]["pixels"] > 500
    assert result["moving"]["change"]["mean_row"] > 150
    assert result["still"]["change"]["pixels"] == 0


def test_exported_clips_play_in_blender(tmp_path):
    """Blender's own glTF importer (Debian's Blender 3.4, headless) reads an exported clip
    file: the armature has our bones, each clip is an action, and the last frame of a clip
    that smiles and opens the jaw is our own pose of it."""
    import json
    import shutil
    import subprocess

    import numpy as np

    from stimuli_gen.build.export import _clips
    from stimuli_gen.characters.assets_io import character
    from stimuli_gen.characters.gltf_write import save_glb

    if shutil.which("blender") is None:
        msg = "Blender is missing (make sysdeps installs Debian's blender)"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)
    ch = character("kip")
    times = np.arange(25) / 24.0
    moving = np.zeros((25, len(ch.rig.names)))
    for name in ("smile", "jaw"):
        moving[:, ch.rig.names.index(name)] = np.linspace(0, 0.8, 25)
    glb = save_glb(
        ch.mesh,
        tmp_path / "kip.glb",
        "kip",
        extend=_clips(ch, [("moving", times, moving), ("still", times, np.zeros_like(moving))]),
    )
    proc = subprocess.run(
        [
            "blender",
            "-b",
            "--factory-startup",
            "--python",
            str(Path(__file__).parent / "blender_check.py"),
            "--",
            str(glb),
            str(tmp_path / "dump"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    line = next((x for x in proc.stdout.splitlines() if x.startswith("RESULT ")), None)
    assert line is not None, proc.stdout[-2000:] + proc.stderr[-2000:]
    result = json.loads(line.removeprefix("RESULT "))
    assert {"head", "jaw", "eye_L", "eye_R"} <= set(result["bones"])
    assert result["shape_keys"] == len(ch.mesh.targets) + 1  # + Blender's Basis
    assert set(result["clips"]) == {"moving", "still"}
    assert result["clips"]["moving"]["frames"] == [0, 24]
    assert result["clips"]["moving"]["moved"] > 0.1
    assert result["clips"]["still"]["moved"] == 0.0
    last = np.load(tmp_path / "dump-moving.npy")
    assert np.abs(last - ch.pose(moving[-1])).max() < 1e-5
    assert np.abs(np.load(tmp_path / "dump-still.npy") - ch.pose({})).max() < 1e-5
