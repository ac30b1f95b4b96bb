"""The ``emostudy`` command. Each part adds its subcommands from its own ``cli`` module.

The parts' ``cli`` modules import only the standard library at import time; a command
imports what it needs when it runs, so ``emostudy --help`` stays fast.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from emostudy import __version__
from emostudy.errors import InputError


def build_parser() -> argparse.ArgumentParser:
    from analysis import cli as analysis_cli
    from emostudy import demo
    from stimuli_gen import cli as stimuli_cli
    from study_app import cli as app_cli

    parser = argparse.ArgumentParser(prog="emostudy", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"emostudy {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    analysis_cli.register(sub)
    stimuli_cli.register(sub)
    app_cli.register(sub)
    demo.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (InputError, FileNotFoundError) as exc:
        # "your input is wrong": one line, exit 2; anything else is a bug and keeps its trace
        print(f"emostudy {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
