"""Subcommands of the stimulus generator: ``emostudy stimuli ...``."""

from __future__ import annotations

import argparse

__all__ = ["register"]


def cmd_cards(args: argparse.Namespace) -> int:
    from emostudy.protocol import load_protocol
    from stimuli_gen.cards import build_cards

    out = build_cards(load_protocol(args.protocol), args.out, size=args.size)
    print(f"wrote test cards (no faces: for dry runs of the app) and {out / 'manifest.json'}")
    return 0


def cmd_characters_build(args: argparse.Namespace) -> int:
    import sys

    from tqdm import tqdm

    from stimuli_gen.assets_io import build_assets

    written = build_assets(progress=lambda ids: tqdm(ids, desc="characters", file=sys.stderr))
    for p in written:
        print(p)
    return 0


def cmd_characters_sheet(args: argparse.Namespace) -> int:
    from pathlib import Path

    from stimuli_gen.sheet import actor_sheet, character_sheet

    out = Path(args.out)
    actors = Path(args.actors_out) if args.actors_out else out.with_name("actors.png")
    print(character_sheet(out, args.size))
    print(actor_sheet(actors, args.size))
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("characters", help="the stylized characters and human actors")
    csub = p.add_subparsers(dest="characters_command", required=True, metavar="ACTION")
    q = csub.add_parser("build", help="build meshes (.glb), rigs and solved poses from the "
                                      "authored YAML in stimuli_gen/assets/")
    q.set_defaults(func=cmd_characters_build)
    q = csub.add_parser("sheet", help="contact sheets: characters × key poses, actors × apex")
    q.add_argument("--out", default="docs/img/characters.png")
    q.add_argument("--actors-out", help="default: actors.png beside --out")
    q.add_argument("--size", type=int, default=256)
    q.set_defaults(func=cmd_characters_sheet)

    p = sub.add_parser("stimuli", help="stimulus folders with a manifest")
    ssub = p.add_subparsers(dest="stimuli_command", required=True, metavar="ACTION")
    q = ssub.add_parser("cards", help="abstract test cards for every stimulus a protocol "
                                      "needs (to dry-run the app; not faces)")
    q.add_argument("--protocol", required=True)
    q.add_argument("--out", required=True)
    q.add_argument("--size", type=int, default=64)
    q.set_defaults(func=cmd_cards)
