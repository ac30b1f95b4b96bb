"""Subcommands of the stimulus generator: ``emostudy stimuli ...``."""

from __future__ import annotations

import argparse
from collections.abc import Iterable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

__all__ = ["register"]


def cmd_cards(args: argparse.Namespace) -> int:
    from emostudy.protocol import load_protocol
    from stimuli_gen.render.cards import build_cards

    out = build_cards(load_protocol(args.protocol), args.out, size=args.size)
    print(f"wrote test cards (no faces: for dry runs of the app) and {out / 'manifest.json'}")
    return 0


def cmd_characters_build(args: argparse.Namespace) -> int:
    from emostudy.progress import tqdm_progress
    from stimuli_gen.characters.assets_io import build_assets

    written = build_assets(progress=tqdm_progress(leave=True))
    for p in written:
        print(p)
    return 0


def cmd_characters_import(args: argparse.Namespace) -> int:
    from stimuli_gen.characters.importer import import_character

    report = import_character(
        args.file, args.id, args.library, sex=args.sex, map_path=args.map, facing=args.facing
    )
    print(report.text())
    print(
        f"wrote {args.library}/{args.id}/: look at preview.png (its seven key poses) and "
        f"edit poses.yaml to change them; next: emostudy train --character {args.id} "
        f"--library {args.library}"
    )
    return 0


def cmd_characters_sheet(args: argparse.Namespace) -> int:
    from pathlib import Path

    from stimuli_gen.render.sheet import actor_sheet, character_sheet

    out = Path(args.out)
    actors = Path(args.actors_out) if args.actors_out else out.with_name("actors.png")
    print(character_sheet(out, args.size))
    print(actor_sheet(actors, args.size))
    return 0


def cmd_performances(args: argparse.Namespace) -> int:
    from emostudy.progress import tqdm_progress
    from stimuli_gen.humans.recordings import write_ravdess

    written = write_ravdess(
        args.out,
        actors=args.actors,
        emotions=args.emotions,
        intensities=args.intensities,
        size=args.size,
        seed=args.seed,
        progress=tqdm_progress(leave=True),
    )
    print(
        f"wrote {len(written)} recordings (mp4 + Live Link Face CSV + 68-point landmarks) "
        f"to {args.out}"
    )
    return 0


def cmd_build(args: argparse.Namespace) -> int:
    from emostudy.progress import tqdm_progress
    from emostudy.protocol import load_protocol
    from stimuli_gen.build.builder import BuildSettings, build_stimuli
    from stimuli_gen.methods.models import MODELS_DIR

    settings = BuildSettings(keyframe_fps=args.keyframe_fps, track=bool(args.input))
    out, reused = build_stimuli(
        load_protocol(args.protocol),
        args.out,
        args.input or args.performances,
        args.models or MODELS_DIR,
        settings,
        workers=args.workers,
        progress=tqdm_progress(),
    )
    print(f"{'reused' if reused else 'built'} {out / 'manifest.json'}")
    return 0


def cmd_metrics(args: argparse.Namespace) -> int:
    import os
    import platform
    from pathlib import Path

    from stimuli_gen.build.metrics import stimulus_metrics, write_metrics_markdown
    from stimuli_gen.methods.models import MODELS_DIR

    stimuli = Path(args.stimuli)
    performances = args.performances or stimuli.parent / f".{stimuli.name}-performances"
    from emostudy.protocol import load_protocol
    from stimuli_gen.render.sheet import stimulus_sheet

    m = stimulus_metrics(
        stimuli, performances, args.models or MODELS_DIR, load_protocol(args.protocol)
    )
    machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"
    sheet = Path(args.out).parent / "img" / "stimuli.png"
    print(stimulus_sheet(stimuli, sheet))
    print(write_metrics_markdown(m, args.out, machine, sheet))
    return 0


def _use_library(args: argparse.Namespace) -> None:
    """The character library of ``--library``, or of ``--protocol``'s character_library."""
    from stimuli_gen.characters.library import use_library

    if getattr(args, "library", None):
        use_library(args.library)
    elif getattr(args, "protocol", None):
        from emostudy.protocol import load_protocol

        library = load_protocol(args.protocol).character_library
        if library:
            use_library(library)


def cmd_check(args: argparse.Namespace) -> int:
    from emostudy.progress import tqdm_progress
    from stimuli_gen.build.check import check_stimuli, report_text, write_check_json

    _use_library(args)

    result = check_stimuli(
        args.stimuli, args.models, workers=args.workers, progress=tqdm_progress()
    )
    if args.json:  # first: `… | head` must not lose the file
        write_check_json(result, args.json)
    print(report_text(result))
    if args.json:
        print(f"wrote {args.json}")
    return 0


def cmd_export_animation(args: argparse.Namespace) -> int:
    from emostudy.progress import tqdm_progress
    from stimuli_gen.build.export import export_animation

    _use_library(args)
    written = export_animation(args.stimuli, args.out, args.format, progress=tqdm_progress())
    print(
        f"wrote {len(written)} {'clip files' if args.format == 'gltf' else 'curves'} to {args.out}"
    )
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    import json

    from emostudy.progress import tqdm_progress
    from stimuli_gen.methods.models import MODELS_DIR
    from stimuli_gen.training.train import SMALL, TrainConfig, retrain_blendshape, train

    if args.character:
        return _train_character(args)
    cfg = SMALL if args.small else TrainConfig()
    if args.seed is not None:
        from dataclasses import replace

        cfg = replace(cfg, seed=args.seed)
    out = args.out or MODELS_DIR
    if args.only == "blendshape":
        metrics = retrain_blendshape(out, cfg, progress=tqdm_progress())
        print(json.dumps({k: metrics[k] for k in ("databases", "blendshape")}, indent=1))
        print(f"replaced the blendshape networks in {out}")
        return 0
    metrics = train(out, cfg, progress=tqdm_progress())
    print(
        json.dumps(
            {
                k: metrics[k]
                for k in ("classifier", "transfer", "adaptation", "blendshape", "observer")
            },
            indent=1,
            default=str,
        )[:4000]
    )
    print(f"wrote the models to {out}")
    return 0


def _train_character(args: argparse.Namespace) -> int:
    import json
    from dataclasses import replace

    from emostudy.progress import tqdm_progress
    from stimuli_gen.characters.library import use_library
    from stimuli_gen.methods.models import MODELS_DIR
    from stimuli_gen.training.character import CHARACTER, SMALL_CHARACTER, train_character

    if not args.library:
        raise SystemExit(
            "emostudy train --character: give --library DIR (where `characters import` put it)"
        )
    if args.only or args.out:
        raise SystemExit(
            "emostudy train --character: --only and --out are for the full "
            "training; its models go to LIBRARY/ID/models/"
        )
    use_library(args.library)
    cfg = SMALL_CHARACTER if args.small else CHARACTER
    if args.seed is not None:
        cfg = replace(cfg, seed=args.seed)
    metrics = train_character(
        args.character, args.models or MODELS_DIR, cfg, progress=tqdm_progress()
    )
    print(
        json.dumps(
            {
                k: metrics[k]
                for k in ("classifier", "matching_primary_character", "adaptation", "observer")
            },
            indent=1,
        )
    )
    print(f"wrote {args.library}/{args.character}/models/")
    return 0


def cmd_live(args: argparse.Namespace) -> int:
    from stimuli_gen.frontend.live import LivePipeline, frame_source, run_live
    from stimuli_gen.frontend.live_web import BrowserFrames

    frames: Iterable[np.ndarray]
    if args.browser:
        # The page's webcam; the frames' rate is the camera's, 24 for the hold-and-fade.
        frames, fps = BrowserFrames(), 24.0
        print(
            f"open http://127.0.0.1:{args.port}/ in a browser on this machine (from "
            f"another one: ssh -L {args.port}:127.0.0.1:{args.port}, since browsers give "
            "the camera to https and localhost pages only)"
        )
    else:
        frames, fps = frame_source(args.video, args.camera)
    _use_library(args)
    # The browser that sends the frames shares this machine's cores.
    pipeline = LivePipeline(
        args.character, args.method, size=args.size, fps=fps, spin=not args.browser
    )
    stats = run_live(
        frames, fps, pipeline, port=args.port, record=args.record, seconds=args.seconds
    )
    d = stats.to_dict()
    print(
        f"{d['frames_shown']} of {d['frames_read']} frames shown at {d['fps']} fps "
        f"(source {fps:g} fps); no face in {d['frames_without_face']}; mean ms per stage: "
        + ", ".join(f"{k} {v}" for k, v in d["ms"].items())
    )
    if args.record:
        print(f"recorded {args.record}")
    return 0


def _actor_id(value: str) -> str:
    if not (len(value) == 2 and value.isdigit() and value != "00"):
        raise argparse.ArgumentTypeError(f"actor ids are two digits 01-99, got {value!r}")
    return value


def _group(sub: argparse._SubParsersAction, name: str, help: str):
    """A command with actions (``emostudy NAME ACTION``)."""
    return sub.add_parser(name, help=help).add_subparsers(
        dest=f"{name}_command", required=True, metavar="ACTION"
    )


def register(sub: argparse._SubParsersAction) -> None:
    _add_performances(sub)
    _add_train(sub)
    _add_live(sub)
    _add_characters(sub)
    _add_stimuli(sub)


def _add_performances(sub: argparse._SubParsersAction) -> None:
    from emostudy.vocabulary import EMOTIONS

    p = sub.add_parser(
        "performances",
        help="the human actors' performances as a RAVDESS "
        "folder (video, Live Link Face CSV, landmarks)",
    )
    p.add_argument("--out", required=True)
    p.add_argument(
        "--actors",
        nargs="+",
        default=["01", "02", "03", "04"],
        type=_actor_id,
        help="01-04 are the authored actors; other two-digit ids are generated",
    )
    p.add_argument("--emotions", nargs="+", default=list(EMOTIONS), choices=EMOTIONS)
    p.add_argument(
        "--intensities", nargs="+", default=["normal", "strong"], choices=["normal", "strong"]
    )
    p.add_argument("--size", type=int, default=512)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=cmd_performances)


def _add_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train",
        help="rebuild the databases and every network of the two "
        "solutions from seeds (needs the train extra; ~35 min)",
    )
    p.add_argument("--out", help="models folder (default: stimuli_gen/models, replaced whole)")
    p.add_argument("--seed", type=int)
    p.add_argument(
        "--small",
        action="store_true",
        help="tiny databases and few epochs: a smoke run, not usable models",
    )
    p.add_argument(
        "--character",
        help="only what an imported character needs (its "
        "CED-3D/2D, adaptation network and observer; minutes): "
        "with --library",
    )
    p.add_argument("--library", help="the character library of --character")
    p.add_argument(
        "--models", help="with --character: the models it adapts from (default: stimuli_gen/models)"
    )
    p.add_argument(
        "--only",
        choices=["blendshape"],
        help="only step 6 on the existing models folder: CBD, CCVD (Interpolation "
        "as the folder has it) and the blendshape networks (about 25 min on "
        "2 cores); run it again whenever Interpolation changes",
    )
    p.set_defaults(func=cmd_train)


def _add_live(sub: argparse._SubParsersAction) -> None:
    from emostudy.vocabulary import HUMAN, METHODS

    p = sub.add_parser(
        "live",
        help="a character follows a face from a video or a camera, "
        "with a preview at http://127.0.0.1:PORT/",
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--video", help="a video file, read at its own pace")
    src.add_argument("--camera", type=int, help="camera number N (/dev/videoN)")
    src.add_argument(
        "--browser",
        action="store_true",
        help="the webcam of the browser that opens the preview page "
        "(getUserMedia); runs until Ctrl-C or 10 s without frames",
    )
    p.add_argument(
        "--character",
        default="nova",
        help="a character the models drive (default: nova, the primary), or an "
        "imported one with --library",
    )
    p.add_argument("--library", help="the character library of an imported --character")
    p.add_argument("--method", default="blendshape", choices=[m for m in METHODS if m != HUMAN])
    p.add_argument("--port", type=int, default=8765, help="preview port on 127.0.0.1")
    p.add_argument("--record", help="save the preview as this .mp4")
    p.add_argument(
        "--seconds",
        type=float,
        help="stop after this long (default: at the video's end; a camera runs until Ctrl-C)",
    )
    p.add_argument("--size", type=int, default=384, help="character render size (px)")
    p.set_defaults(func=cmd_live)


def _add_characters(sub: argparse._SubParsersAction) -> None:
    csub = _group(sub, "characters", "the stylized characters and human actors")
    q = csub.add_parser(
        "build",
        help="build meshes (.glb), rigs and solved poses from the "
        "authored YAML in stimuli_gen/characters/assets/",
    )
    q.set_defaults(func=cmd_characters_build)
    q = csub.add_parser(
        "import",
        help="a glTF or VRM character with blend shapes → your "
        "character library (rig, ARKit setup poses, key poses, "
        "framing)",
    )
    q.add_argument("file", help="a .glb, .gltf or .vrm (VRM 0.x or 1.0)")
    q.add_argument("--id", required=True, help="its id in protocols (lower case, a-z0-9_)")
    q.add_argument("--library", required=True, help="your character library folder")
    q.add_argument("--sex", choices=["female", "male"], default="female")
    q.add_argument(
        "--map",
        help="YAML: names (target → ARKit), arkit and emotions poses for what the names do not say",
    )
    q.add_argument(
        "--facing",
        choices=["+z", "-z"],
        help="which way the face looks (default: found from its morph targets)",
    )
    q.set_defaults(func=cmd_characters_import)
    q = csub.add_parser("sheet", help="contact sheets: characters × key poses, actors × apex")
    q.add_argument("--out", default="docs/img/characters.png")
    q.add_argument("--actors-out", help="default: actors.png beside --out")
    q.add_argument("--size", type=int, default=256)
    q.set_defaults(func=cmd_characters_sheet)


def _add_stimuli(sub: argparse._SubParsersAction) -> None:
    ssub = _group(sub, "stimuli", "stimulus folders with a manifest")
    q = ssub.add_parser(
        "cards",
        help="abstract test cards for every stimulus a protocol "
        "needs (to dry-run the app; not faces)",
    )
    for flag in ("--protocol", "--out"):
        q.add_argument(flag, required=True)
    q.add_argument("--size", type=int, default=64)
    q.set_defaults(func=cmd_cards)
    q = ssub.add_parser(
        "build",
        help="render every stimulus the protocol needs with the "
        "three methods, and write manifest.json (reused when "
        "its inputs are unchanged)",
    )
    for flag in ("--protocol", "--out"):
        q.add_argument(flag, required=True)
    src = q.add_mutually_exclusive_group()
    src.add_argument(
        "--performances",
        help="RAVDESS-layout folder of the human takes (video, "
        "Live Link Face CSV, landmarks); default: "
        "generated",
    )
    src.add_argument(
        "--input",
        help="RAVDESS-layout folder of real faces: videos (tracked), "
        "photos (tracked, held) or Live Link Face CSVs alone "
        "(rendered on the take's actor)",
    )
    q.add_argument("--models", help="models folder (default: stimuli_gen/models)")
    q.add_argument("--workers", type=int, help="render processes (default: one per core)")
    q.add_argument(
        "--keyframe-fps",
        type=float,
        help="Interpolation's keyframe rate (default: the models' config, 4; the paper: 3-4)",
    )
    q.set_defaults(func=cmd_build)
    q = ssub.add_parser(
        "check",
        help="read every stimulus with a classifier that did not make "
        "it: recognition per method and media, and the "
        "stimuli that do not show their emotion",
    )
    q.add_argument("--stimuli", required=True, help="a folder made by `stimuli build`")
    q.add_argument("--models", help="models folder (default: stimuli_gen/models)")
    q.add_argument("--workers", type=int, help="processes (default: one per core)")
    q.add_argument("--json", help="write every reading as JSON here (docs/contracts.md)")
    lib = q.add_mutually_exclusive_group()
    lib.add_argument("--protocol", help="its protocol, for its character_library")
    lib.add_argument("--library", help="the character library of its imported characters")
    q.set_defaults(func=cmd_check)
    q = ssub.add_parser(
        "export-animation",
        help="the animation of every character stimulus: "
        "its ARKit weights and controller curves "
        "(CSV), or glTF clips for three.js/Blender",
    )
    q.add_argument("--stimuli", required=True, help="a folder made by `stimuli build`")
    q.add_argument("--out", required=True, help="a new folder (replaced whole)")
    q.add_argument("--format", choices=["gltf", "csv"], default="gltf")
    lib = q.add_mutually_exclusive_group()
    lib.add_argument("--protocol", help="its protocol, for its character_library")
    lib.add_argument("--library", help="the character library of its imported characters")
    q.set_defaults(func=cmd_export_animation)
    q = ssub.add_parser(
        "metrics",
        help="retarget error, jitter and observer-model recognition "
        "of a built stimulus set, as Markdown",
    )
    q.add_argument("--stimuli", required=True, help="a folder made by `stimuli build`")
    q.add_argument(
        "--protocol",
        default="protocols/mm23.yaml",
        help="its protocol (its practice stimuli are left out)",
    )
    q.add_argument(
        "--performances", help="its human takes (default: the build's generated folder beside it)"
    )
    q.add_argument("--models", help="models folder (default: stimuli_gen/models)")
    q.add_argument("--out", default="docs/stimuli-metrics.md")
    q.set_defaults(func=cmd_metrics)
