"""The stimulus generator's subcommands and their arguments (``emostudy stimuli ...``,
``train``, ``live``, ``characters``, ``performances``); what each does is
``stimuli_gen/commands.py``."""

from __future__ import annotations

import argparse

from stimuli_gen import commands

__all__ = ["register"]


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
    p.set_defaults(func=commands.cmd_performances)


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
    p.set_defaults(func=commands.cmd_train)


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
    p.set_defaults(func=commands.cmd_live)


def _add_characters(sub: argparse._SubParsersAction) -> None:
    csub = _group(sub, "characters", "the stylized characters and human actors")
    q = csub.add_parser(
        "build",
        help="build meshes (.glb), rigs and solved poses from the "
        "authored YAML in stimuli_gen/characters/assets/",
    )
    q.set_defaults(func=commands.cmd_characters_build)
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
    q.set_defaults(func=commands.cmd_characters_import)
    q = csub.add_parser("sheet", help="contact sheets: characters × key poses, actors × apex")
    q.add_argument("--out", default="docs/img/characters.png")
    q.add_argument("--actors-out", help="default: actors.png beside --out")
    q.add_argument("--size", type=int, default=256)
    q.set_defaults(func=commands.cmd_characters_sheet)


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
    q.set_defaults(func=commands.cmd_cards)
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
    q.set_defaults(func=commands.cmd_build)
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
    q.set_defaults(func=commands.cmd_check)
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
    q.set_defaults(func=commands.cmd_export_animation)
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
    q.set_defaults(func=commands.cmd_metrics)
