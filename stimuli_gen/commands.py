"""What the stimulus generator's subcommands do: one ``cmd_*`` function per command, each
importing what it needs when it runs (``stimuli_gen/cli.py`` declares their arguments)."""

from __future__ import annotations

import argparse
from collections.abc import Iterable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np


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
