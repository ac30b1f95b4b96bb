"""The ``emostudy`` command. Each part adds its subcommands from its own ``cli`` module."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from analysis import cli as analysis_cli
from analysis._design import DesignError
from emostudy import __version__, demo
from emostudy.errors import UsageError
from emostudy.manifest import ManifestError
from emostudy.protocol import ProtocolError
from emostudy.rawcsv import RawCsvError
from stimuli_gen import cli as stimuli_cli
from stimuli_gen.arkit import BlendshapeFileError
from stimuli_gen.build import RecordingError
from stimuli_gen.ravdess import RavdessNameError
from study_app import cli as app_cli
from study_app.db import DatabaseMismatch

# Errors that mean "your input is wrong": exit 2 with the message, no traceback.
INPUT_ERRORS = (ProtocolError, RawCsvError, ManifestError, DesignError, FileNotFoundError,
                DatabaseMismatch, BlendshapeFileError, RecordingError, RavdessNameError)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="emostudy", description=__doc__)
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
    except (*INPUT_ERRORS, UsageError) as exc:
        print(f"emostudy {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
