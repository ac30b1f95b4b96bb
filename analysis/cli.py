"""Subcommands of the analysis part: analyze, anova, simulate."""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import pandas as pd
from tqdm import tqdm

from analysis._design import DesignError, build_design
from analysis.anova import ANOVA_COLUMNS, CORRECTIONS, anova_from_design
from analysis.plan import run_plan
from analysis.report import effects_json, write_report
from analysis.simulate import PAPER_EFFECTS, load_effects, simulate_raw
from emostudy._io import atomic_write_text
from emostudy.errors import UsageError
from emostudy.protocol import load_protocol
from emostudy.rawcsv import read_raw_csv, write_raw_csv

__all__ = ["register"]


def _progress(desc: str):
    return lambda items: tqdm(items, desc=desc, unit="anova", file=sys.stderr,
                              disable=None, leave=False)


def analyze_file(raw_path: Path, protocol_path: Path, out: Path,
                 drop_incomplete: bool = False) -> Path:
    protocol = load_protocol(protocol_path)
    raw = read_raw_csv(raw_path, protocol)
    results = run_plan(raw, protocol, drop_incomplete=drop_incomplete,
                       progress=_progress("analysing"))
    source = {"path": raw_path.name, "sha256": hashlib.sha256(raw_path.read_bytes()).hexdigest(),
              "rows": int(len(raw)), "participants": int(raw["participant_id"].nunique())}
    for res in results.anovas:
        if res.dropped:
            print(f"{res.label}: dropped incomplete participant(s) {list(res.dropped)}",
                  file=sys.stderr)
    return write_report(results, out, source)


def cmd_analyze(args: argparse.Namespace) -> int:
    index = analyze_file(Path(args.raw), Path(args.protocol), Path(args.out),
                         drop_incomplete=args.drop_incomplete)
    print(f"report: {index}")
    return 0


def cmd_anova(args: argparse.Namespace) -> int:
    path = Path(args.data)
    try:
        data = pd.read_csv(path)
    except (pd.errors.ParserError, UnicodeDecodeError, pd.errors.EmptyDataError) as exc:
        raise DesignError(f"{path}: not a readable CSV: {exc}") from None
    try:
        design = build_design(data, dv=args.dv, subject=args.subject, within=args.within,
                              between=args.between, drop_incomplete=args.drop_incomplete)
    except DesignError as exc:
        raise DesignError(f"{path}: {exc}") from None
    if design.dropped:
        print(f"dropped incomplete subject(s): {list(design.dropped)}", file=sys.stderr)
    table = anova_from_design(design, correction=args.correction, ss_type=args.ss_type)
    with pd.option_context("display.width", 200, "display.max_columns", len(ANOVA_COLUMNS)):
        print(table[["effect", "df1", "df2", "F", "p", "np2", "ges", "sphericity", "mauchly_W",
                     "mauchly_p", "eps_gg", "eps_hf", "correction", "df1_corrected",
                     "df2_corrected", "p_corrected"]].to_string(index=False))
    if args.json:
        payload = {"effects": effects_json(table), "n_subjects": design.n_subjects,
                   "dropped": [str(s) for s in design.dropped], "correction": args.correction,
                   "ss_type": args.ss_type}
        atomic_write_text(args.json, json.dumps(payload, indent=1) + "\n")
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    protocol = load_protocol(args.protocol)
    try:
        effects = load_effects(args.effects) if args.effects else PAPER_EFFECTS
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    raw = simulate_raw(protocol, n_participants=args.participants, seed=args.seed,
                       effects=effects)
    write_raw_csv(raw, args.out)
    print(f"wrote {len(raw)} trials of {args.participants} participants to {args.out}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("analyze", help="every table and figure of a protocol's plan from a "
                                       "raw trial CSV")
    p.add_argument("raw", help="raw trial CSV (docs/contracts.md)")
    p.add_argument("--protocol", required=True)
    p.add_argument("--out", required=True, help="report folder (replaced whole)")
    p.add_argument("--drop-incomplete", action="store_true",
                   help="drop participants with missing cells (and say which)")
    p.set_defaults(func=cmd_analyze)

    p = sub.add_parser("anova", help="repeated-measures / mixed ANOVA of any long-format CSV")
    p.add_argument("data")
    p.add_argument("--dv", required=True)
    p.add_argument("--subject", required=True)
    p.add_argument("--within", nargs="+", default=[])
    p.add_argument("--between", nargs="+", default=[])
    p.add_argument("--correction", choices=CORRECTIONS, default="auto")
    p.add_argument("--ss-type", type=int, choices=(2, 3), default=3)
    p.add_argument("--drop-incomplete", action="store_true")
    p.add_argument("--json", help="write the effects as JSON here")
    p.set_defaults(func=cmd_anova)

    p = sub.add_parser("simulate", help="a simulated raw trial CSV with known true effects")
    p.add_argument("--protocol", required=True)
    p.add_argument("--participants", type=int, default=24)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--effects", help="YAML/JSON of true effects (default: shaped like the paper)")
    p.add_argument("--out", required=True)
    p.set_defaults(func=cmd_simulate)
