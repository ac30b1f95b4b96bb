"""Our renders beside three.js' (the reference for "as authored", in headless Chromium) for
each character and pose: side-by-side sheets and the SSIM of the face region.

    .venv/bin/python scripts/threejs_compare.py [--out docs/images/threejs]

Our four characters (their built .glb) and the test avatars (VRoid- and Ready Player
Me-like, compressed with meshopt + WebP as the web does, then imported): each rendered
neutral and in its six key poses by our renderer and by three.js (GLTFLoader, the file's
materials, the study camera, an ambient and a directional light from our light's
direction). Needs `make tools` (three.js, glTF-Transform) and Debian's Chromium.
"""

from __future__ import annotations

import argparse
import base64
import functools
import http.server
import io
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emostudy.chromium import launch_chromium  # noqa: E402
from emostudy.vocabulary import EMOTIONS  # noqa: E402
from stimuli_gen.render.renderer import Camera, Renderer  # noqa: E402
from stimuli_gen.render.shaders import LIGHT  # noqa: E402

THREE = ROOT / ".tools" / "node_modules" / "three"
CLI = ROOT / ".tools" / "node_modules" / "@gltf-transform" / "cli" / "bin" / "cli.js"
PAGE = Path(__file__).parent / "threejs" / "render.html"


def ssim(a: np.ndarray, b: np.ndarray) -> float:
    """Mean SSIM of two grey images (0–255), Gaussian window σ 1.5 (Wang et al. 2004)."""
    from scipy.ndimage import gaussian_filter

    a, b = a.astype(np.float64), b.astype(np.float64)
    c1, c2 = (0.01 * 255) ** 2, (0.03 * 255) ** 2

    def blur(x):
        return gaussian_filter(x, 1.5, truncate=3.5)

    ma, mb = blur(a), blur(b)
    va, vb, cov = blur(a * a) - ma**2, blur(b * b) - mb**2, blur(a * b) - ma * mb
    s = ((2 * ma * mb + c1) * (2 * cov + c2)) / ((ma**2 + mb**2 + c1) * (va + vb + c2))
    return float(s.mean())


def _grey(img: np.ndarray) -> np.ndarray:
    return img[..., :3].astype(np.float64) @ [0.299, 0.587, 0.114]


def _ours(cid: str, library: Path | None):
    """(character, file, root matrix, poses for the page) of one character."""
    from stimuli_gen.characters.assets_io import BUILT, character
    from stimuli_gen.characters.gltf_write import _BONE_OF
    from stimuli_gen.characters.library import use_library

    use_library(library)
    try:
        ch = character(cid)
    finally:
        use_library(None)
    poses = []
    for e in EMOTIONS:
        targets, joints = ch.rig.evaluate(ch.key_poses[e])
        bones = [
            [_BONE_OF.get(j, j), [float(v) for v in ch.mesh.joints[j].axis], float(a)]
            for j, a in joints.items()
            if j in ch.mesh.joints and library is None
        ]
        poses.append({"targets": {k: float(v) for k, v in targets.items()}, "bones": bones})
    glb = BUILT / "characters" / cid / f"{cid}.glb" if library is None else None
    return ch, glb, poses


def _imported(path: Path, cid: str, library: Path, map_path: Path | None = None):
    """``path`` imported into ``library``: (id, file, the importer's root matrix, library)."""
    from stimuli_gen.characters import importer
    from stimuli_gen.characters.gltf import GltfDocument
    from stimuli_gen.characters.scene import read_scene

    importer.import_character(path, cid, library, map_path=map_path)
    doc = GltfDocument(path)
    scene = read_scene(doc)
    vrm, bones, _ = importer._vrm(doc, scene)
    for k, v in importer._named_bones(doc).items():
        bones.setdefault(k, v)
    frame, _ = importer.frame_head(scene, bones.get("head"), None, vrm)
    return cid, path, frame, library


def _avatars(tmp: Path) -> list[tuple[str, Path, np.ndarray, Path]]:
    """The test avatars compressed and imported."""
    from stimuli_gen.characters.avatars import rpm_like, vroid_like, web_compressed

    out = []
    for cid, make, ext in (("vroid_like", vroid_like, "vrm"), ("rpm_like", rpm_like, "glb")):
        web = web_compressed(make(tmp / f"{cid}.{ext}"), tmp / f"{cid}_web.glb", "meshopt", CLI)
        out.append(_imported(web, cid, tmp / "library"))
    return out


def _serve(folder: Path):
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args) -> None:
            pass

    server = http.server.ThreadingHTTPServer(
        ("127.0.0.1", 0), functools.partial(Quiet, directory=str(folder))
    )
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "images" / "threejs")
    ap.add_argument(
        "--file",
        action="append",
        default=[],
        metavar="PATH:ID[:MAP]",
        help="compare this character file instead (imported with its map file, if given)",
    )
    args = ap.parse_args(argv)
    from playwright.sync_api import sync_playwright

    from stimuli_gen.characters.catalog import CHARACTER_IDS
    from stimuli_gen.characters.landmarks import landmark_vertices

    args.out.mkdir(parents=True, exist_ok=True)
    renderer, cam = Renderer(512), Camera(512)
    rows = []
    with tempfile.TemporaryDirectory() as t:
        tmp = Path(t)
        site = tmp / "site"
        site.mkdir()
        (site / "index.html").write_bytes(PAGE.read_bytes())
        (site / "three").symlink_to(THREE, target_is_directory=True)
        if args.file:
            jobs = []
            for spec in args.file:
                path, cid, *mp = spec.split(":")
                jobs.append(_imported(Path(path), cid, tmp / "library", *map(Path, mp)))
        else:
            jobs = [(cid, None, np.eye(4), None) for cid in CHARACTER_IDS] + _avatars(tmp)
        server = _serve(site)
        url = f"http://127.0.0.1:{server.server_address[1]}"
        with sync_playwright() as pw:
            ctx = launch_chromium(pw, tmp / "profile", ("--enable-unsafe-swiftshader",))
            page = ctx.new_page()
            page.goto(f"{url}/index.html")
            page.wait_for_function("window.ready === true", timeout=30_000)
            for cid, file, root, library in jobs:
                ch, glb, poses = _ours(cid, library)
                src = file or glb
                (site / f"{cid}.glb").symlink_to(src)
                light = [float(v) * 5 for v in LIGHT]
                start = time.perf_counter()
                shots = page.evaluate(
                    "a => window.renderPoses(a[0], a[1], a[2], a[3])",
                    [f"/{cid}.glb", root.T.reshape(-1).tolist(), light, poses],
                )
                per_frame = (time.perf_counter() - start) / len(poses)
                theirs = [
                    np.asarray(Image.open(io.BytesIO(base64.b64decode(s.split(",")[1]))))[..., :3]
                    for s in shots
                ]
                pts = cam.project(ch.mesh.positions[landmark_vertices(ch.mesh)])
                (x0, y0), (x1, y1) = pts.min(0) - 10, pts.max(0) + 10
                box = (slice(max(int(y0), 0), int(y1)), slice(max(int(x0), 0), int(x1)))
                sheet = Image.new("RGB", (192 * len(EMOTIONS), 384), "white")
                scores = []
                for k, e in enumerate(EMOTIONS):
                    mine = renderer.render(
                        ch.pose(ch.key_poses[e]), ch.mesh.colors, ch.mesh.faces
                    ).copy()
                    scores.append(ssim(_grey(mine)[box], _grey(theirs[k])[box]))
                    for r, img in enumerate((mine, theirs[k])):
                        sheet.paste(Image.fromarray(img).resize((192, 192)), (192 * k, 192 * r))
                sheet.save(args.out / f"{cid}.png")
                rows.append((cid, scores))
                print(
                    cid,
                    " ".join(f"{s:.3f}" for s in scores),
                    f"(three.js {1000 * per_frame:.0f} ms a frame with the load, PNG included)",
                    flush=True,
                )
            ctx.close()
        server.shutdown()
    print("\n| character | " + " | ".join(EMOTIONS) + " | mean |")
    print("|---|" + "---|" * (len(EMOTIONS) + 1))
    for cid, scores in rows:
        cells = " | ".join(f"{s:.2f}" for s in scores)
        print(f"| {cid} | {cells} | {np.mean(scores):.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
