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


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("stimuli", help="stimulus folders with a manifest")
    ssub = p.add_subparsers(dest="stimuli_command", required=True, metavar="ACTION")
    q = ssub.add_parser("cards", help="abstract test cards for every stimulus a protocol "
                                      "needs (to dry-run the app; not faces)")
    q.add_argument("--protocol", required=True)
    q.add_argument("--out", required=True)
    q.add_argument("--size", type=int, default=64)
    q.set_defaults(func=cmd_cards)
