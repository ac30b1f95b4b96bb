"""``emostudy demo``: the platform end to end on one machine, in minutes.

1. stimuli  — ``stimuli build``: the three methods on the four characters, rendered
              (reused when its inputs are unchanged); ``--stimuli cards`` writes abstract
              test cards instead (seconds; for a dry run of the app);
2. serve    — the study app on 127.0.0.1 (gunicorn, SQLite), a fresh database;
3. bots     — 24 participants take every trial over HTTP; with built stimuli they are
              perceiving bots (the observer model judges what is served), with test
              cards they answer at random (a dry run);
4. export   — the raw trial CSV from the database;
5. analyse  — the protocol's plan on that export → HTML report;
6. and, beside it, the analysis of a simulated study with the paper's effect sizes, so a
   newcomer sees what a report with real effects looks like.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

__all__ = ["register", "run_demo"]


def _stimuli(protocol, folder: Path, kind: str, settings=None) -> Path:
    from emostudy.manifest import ManifestError, load_manifest, missing_for_protocol

    if kind == "build":
        from emostudy.progress import tqdm_progress
        from stimuli_gen.build.builder import BuildSettings, build_stimuli

        print(f"[1/5] stimuli: building {folder} (or reusing it when its inputs are unchanged)")
        out, _ = build_stimuli(
            protocol,
            folder,
            settings=settings or BuildSettings(),
            progress=tqdm_progress(),
            log=lambda m: print(f"      {m}"),
        )
        return out
    from stimuli_gen.render.cards import build_cards

    try:
        manifest = load_manifest(folder)
        if (
            manifest.generator.name == "emostudy.stimuli_gen.render.cards"
            and not missing_for_protocol(manifest, protocol)
        ):
            print(f"[1/5] stimuli: reusing the test cards in {folder}")
            return folder
    except ManifestError:
        pass
    print(f"[1/5] stimuli: writing test cards to {folder} (abstract pictures, no faces)")
    return build_cards(protocol, folder, size=128)


def run_demo(
    protocol_path: Path,
    out: Path,
    participants: int = 24,
    seed: int = 7,
    stimuli_kind: str = "build",
    build_settings=None,
) -> Path:
    from analysis.cli import analyze_file
    from analysis.simulate import simulate_raw
    from emostudy.atomic import atomic_write_text
    from emostudy.progress import tqdm_progress
    from emostudy.protocol import load_protocol
    from emostudy.rawcsv import write_raw_csv
    from study_app import db
    from study_app.bots import run_bots, timing_summary
    from study_app.export import raw_csv
    from study_app.server import ServerProcess

    protocol = load_protocol(protocol_path)
    out.mkdir(parents=True, exist_ok=True)
    stimuli = _stimuli(
        protocol,
        out / ("stimuli" if stimuli_kind == "build" else "cards"),
        stimuli_kind,
        build_settings,
    )
    instance = out / "instance"
    shutil.rmtree(instance, ignore_errors=True)
    print("[2/5] serve: starting the study app on 127.0.0.1")
    with ServerProcess(
        ["--protocol", str(protocol_path), "--stimuli", str(stimuli), "--seed", str(seed)],
        instance=instance,
        log=out / "server.log",
    ) as srv:
        print(f"      {srv.url}/ (log: {out / 'server.log'})")
        print(
            f"[3/5] bots: {participants} participants take all "
            f"{len(protocol.trials(protocol.levels(protocol.stimulus_kind_by)[0])) + 1} "
            "trials"
            + (
                " (perceiving: the observer model judges each stimulus)"
                if stimuli_kind == "build"
                else " (random answers)"
            )
        )
        policy = None
        if stimuli_kind == "build":
            from study_app.bots import load_policy

            policy = load_policy("perceiving", seed)
        results = run_bots(
            srv.url,
            participants,
            seed=seed,
            policy=policy,
            progress=tqdm_progress(leave=True),
            concurrency=4,
        )
    print(f"      {timing_summary(results, policy)}")
    failed = [r for r in results if r.error]
    if failed:
        raise RuntimeError(
            f"{len(failed)} bots failed, e.g. {failed[0].error}; see {out / 'server.log'}"
        )
    engine = db.make_engine(db.default_url(instance))
    raw_path = atomic_write_text(out / "raw.csv", raw_csv(engine, protocol))
    engine.dispose()
    print(f"[4/5] export: {raw_path}")
    index = analyze_file(raw_path, protocol_path, out / "report")
    what = "the perceiving bots' study" if stimuli_kind == "build" else "the dry run"
    print(f"[5/5] report of {what}: {index.resolve()}")
    sim = out / "simulated"
    sim.mkdir(exist_ok=True)
    sim_raw = write_raw_csv(
        simulate_raw(protocol, n_participants=participants, seed=seed), sim / "raw.csv", protocol
    )
    sim_index = analyze_file(sim_raw, protocol_path, sim / "report")
    print(f"      report of a simulated study with the paper's effects: {sim_index.resolve()}")
    return index


def cmd_demo(args: argparse.Namespace) -> int:
    try:
        run_demo(Path(args.protocol), Path(args.out), args.participants, args.seed, args.stimuli)
    except RuntimeError as exc:
        print(f"emostudy demo: {exc}", file=sys.stderr)
        return 1
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="stimuli → app → bots → export → report, on this machine")
    p.add_argument("--protocol", required=True)
    p.add_argument("--participants", type=int, default=24)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--out", default="demo-output")
    p.add_argument(
        "--stimuli",
        choices=["build", "cards"],
        default="build",
        help="render the real stimuli (default) or write test cards (fast)",
    )
    p.set_defaults(func=cmd_demo)
