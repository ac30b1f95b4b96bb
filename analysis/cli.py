"""Subcommands of the analysis part: analyze, anova, glmm, power, simulate."""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

from emostudy.errors import UsageError

__all__ = ["register"]


def analyze_file(
    raw_path: Path, protocol_path: Path, out: Path, drop_incomplete: bool = False
) -> Path:
    from analysis.plan import run_plan
    from analysis.report import write_report
    from emostudy.progress import tqdm_progress
    from emostudy.protocol import load_protocol
    from emostudy.rawcsv import read_raw_csv

    protocol = load_protocol(protocol_path)
    raw = read_raw_csv(raw_path, protocol)
    results = run_plan(raw, protocol, drop_incomplete=drop_incomplete, progress=tqdm_progress())
    source = {
        "path": raw_path.name,
        "sha256": hashlib.sha256(raw_path.read_bytes()).hexdigest(),
        "rows": int(len(raw)),
        "participants": int(raw["participant_id"].nunique()),
    }
    for res in results.anovas:
        if res.dropped:
            print(
                f"{res.label}: dropped incomplete participant(s) {list(res.dropped)}",
                file=sys.stderr,
            )
    return write_report(results, out, source)


def cmd_analyze(args: argparse.Namespace) -> int:
    index = analyze_file(
        Path(args.raw), Path(args.protocol), Path(args.out), drop_incomplete=args.drop_incomplete
    )
    print(f"report: {index}")
    return 0


def cmd_anova(args: argparse.Namespace) -> int:
    import pandas as pd

    from analysis._design import DesignError, build_design
    from analysis.anova import ANOVA_COLUMNS, CORRECTIONS, anova_from_design
    from analysis.report import effects_json
    from emostudy.atomic import atomic_write_text
    from emostudy.rawcsv import check_csv_budget

    if args.correction not in CORRECTIONS:
        raise UsageError(
            f"--correction must be one of {', '.join(CORRECTIONS)}, got {args.correction!r}"
        )
    path = Path(args.data)
    check_csv_budget(path)
    try:
        data = pd.read_csv(path)
    except (pd.errors.ParserError, UnicodeDecodeError, pd.errors.EmptyDataError) as exc:
        raise DesignError(f"{path}: not a readable CSV: {exc}") from None
    try:
        design = build_design(
            data,
            dv=args.dv,
            subject=args.subject,
            within=args.within,
            between=args.between,
            drop_incomplete=args.drop_incomplete,
        )
    except DesignError as exc:
        raise DesignError(f"{path}: {exc}") from None
    if design.dropped:
        print(f"dropped incomplete subject(s): {list(design.dropped)}", file=sys.stderr)
    table = anova_from_design(design, correction=args.correction, ss_type=args.ss_type)
    with pd.option_context("display.width", 200, "display.max_columns", len(ANOVA_COLUMNS)):
        print(
            table[
                [
                    "effect",
                    "df1",
                    "df2",
                    "F",
                    "p",
                    "np2",
                    "ges",
                    "sphericity",
                    "mauchly_W",
                    "mauchly_p",
                    "eps_gg",
                    "eps_hf",
                    "correction",
                    "df1_corrected",
                    "df2_corrected",
                    "p_corrected",
                ]
            ].to_string(index=False)
        )
    if args.json:
        payload = {
            "effects": effects_json(table),
            "n_subjects": design.n_subjects,
            "dropped": [str(s) for s in design.dropped],
            "correction": args.correction,
            "ss_type": args.ss_type,
        }
        atomic_write_text(args.json, json.dumps(payload, indent=1) + "\n")
    return 0


def cmd_glmm(args: argparse.Namespace) -> int:
    import pandas as pd

    from analysis._design import DesignError
    from analysis.glmm import glmm_binomial
    from emostudy.atomic import atomic_write_text
    from emostudy.rawcsv import check_csv_budget

    path = Path(args.data)
    check_csv_budget(path)
    try:
        data = pd.read_csv(path, dtype=str, keep_default_na=False, na_values=[""])
    except (pd.errors.ParserError, UnicodeDecodeError, pd.errors.EmptyDataError) as exc:
        raise DesignError(f"{path}: not a readable CSV: {exc}") from None
    try:
        fit = glmm_binomial(data, args.dv, args.fixed, args.groups, se=args.se)
    except DesignError as exc:
        raise DesignError(f"{path}: {exc}") from None
    with pd.option_context("display.width", 200):
        print(
            f"binomial GLMM (logit), Laplace approximation; {fit.n} rows; "
            f"Wald SEs by the {fit.se_route} route"
        )
        print(fit.fixed.to_string(index=False))
        print(fit.random[["group", "variance", "sd", "levels"]].to_string(index=False))
        print(
            f"log-likelihood {fit.loglik:.4f}, AIC {fit.aic:.4f}"
            + ("" if fit.converged else "  (the optimiser did not report convergence)")
        )
    if args.json:
        atomic_write_text(args.json, json.dumps(fit.to_json(), indent=1) + "\n")
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from analysis.simulate import PAPER_EFFECTS, load_effects, simulate_raw
    from emostudy.protocol import load_protocol
    from emostudy.rawcsv import write_raw_csv

    protocol = load_protocol(args.protocol)
    try:
        effects = load_effects(args.effects) if args.effects else PAPER_EFFECTS
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    raw = simulate_raw(protocol, n_participants=args.participants, seed=args.seed, effects=effects)
    write_raw_csv(raw, args.out, protocol)
    print(f"wrote {len(raw)} trials of {args.participants} participants to {args.out}")
    return 0


def cmd_power(args: argparse.Namespace) -> int:
    from analysis.power import effects_from_raw, power_analysis, write_power
    from analysis.simulate import PAPER_EFFECTS, load_effects
    from emostudy.progress import tqdm_progress
    from emostudy.protocol import load_protocol
    from emostudy.rawcsv import read_raw_csv

    protocol = load_protocol(args.protocol)
    try:
        if args.effect_from:
            effects = effects_from_raw(read_raw_csv(args.effect_from, protocol), protocol)
        else:
            effects = load_effects(args.effects) if args.effects else PAPER_EFFECTS
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    table = power_analysis(
        protocol,
        effects,
        args.n,
        sims=args.sims,
        seed=args.seed,
        workers=args.workers,
        progress=tqdm_progress(leave=True),
    )
    write_power(table, args.out)
    main = table[table["test"] == "method"]
    wide = main.pivot_table(
        index=["analysis", "measure", "split"], columns="n", values="power", sort=False
    )
    print(
        f"power of the method main effect ({args.sims} simulated studies per n, "
        f"alpha {protocol.analysis.alpha}):"
    )
    print(wide.round(3).to_string())
    print(f"every test: {args.out}/power.csv; figure: {args.out}/power.png")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "analyze", help="every table and figure of a protocol's plan from a raw trial CSV"
    )
    p.add_argument("raw", help="raw trial CSV (docs/contracts.md)")
    p.add_argument("--protocol", required=True)
    p.add_argument("--out", required=True, help="report folder (replaced whole)")
    p.add_argument(
        "--drop-incomplete",
        action="store_true",
        help="drop participants with missing cells (and say which)",
    )
    p.set_defaults(func=cmd_analyze)

    p = sub.add_parser("anova", help="repeated-measures / mixed ANOVA of any long-format CSV")
    p.add_argument("data")
    p.add_argument("--dv", required=True)
    p.add_argument("--subject", required=True)
    p.add_argument("--within", nargs="+", default=[])
    p.add_argument("--between", nargs="+", default=[])
    p.add_argument(
        "--correction",
        default="auto",
        metavar="{auto,gg,hf,none}",
        help="sphericity correction (default: auto, by Mauchly's test)",
    )
    p.add_argument("--ss-type", type=int, choices=(2, 3), default=3)
    p.add_argument("--drop-incomplete", action="store_true")
    p.add_argument("--json", help="write the effects as JSON here")
    p.set_defaults(func=cmd_anova)

    p = sub.add_parser(
        "glmm",
        help="binomial GLMM of any long-format CSV (one 0/1 row per "
        "trial) by the Laplace approximation, as lme4's glmer",
    )
    p.add_argument("data")
    p.add_argument("--dv", required=True, help="the 0/1 outcome column")
    p.add_argument(
        "--fixed",
        nargs="+",
        required=True,
        help="fixed factors (treatment contrasts, the first level the reference)",
    )
    p.add_argument(
        "--groups",
        nargs="+",
        required=True,
        help="grouping columns, each with a random intercept (crossed or nested)",
    )
    p.add_argument(
        "--se",
        choices=("glmer", "exact", "rx"),
        default="glmer",
        help="Wald SEs: glmer's Hessian as glmer computes it (default), the same "
        "Hessian with PIRLS converged, or RX (θ treated as known)",
    )
    p.add_argument("--json", help="write the fit as JSON here")
    p.set_defaults(func=cmd_glmm)

    p = sub.add_parser(
        "power",
        help="power of every test of the plan at given sample sizes, "
        "by simulating studies through the real analysis",
    )
    p.add_argument("--protocol", required=True)
    src = p.add_mutually_exclusive_group()
    src.add_argument(
        "--effect-from",
        metavar="RAW_CSV",
        help="take the true effects from an observed raw CSV's means",
    )
    src.add_argument(
        "--effects", metavar="FILE", help="effects YAML (as for simulate); default: the paper's"
    )
    p.add_argument(
        "--n",
        type=int,
        nargs="+",
        default=[8, 12, 16, 24],
        help="total participants (split over the media conditions)",
    )
    p.add_argument("--sims", type=int, default=500)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, help="processes (default: one per core)")
    p.add_argument("--out", default="power")
    p.set_defaults(func=cmd_power)

    p = sub.add_parser("simulate", help="a simulated raw trial CSV with known true effects")
    p.add_argument("--protocol", required=True)
    p.add_argument("--participants", type=int, default=24)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--effects", help="YAML/JSON of true effects (default: shaped like the paper)")
    p.add_argument("--out", required=True)
    p.set_defaults(func=cmd_simulate)
