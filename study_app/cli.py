"""Subcommands of the study app: serve, admin, export, bots."""

from __future__ import annotations

import argparse
import getpass
import os
import sys
from pathlib import Path

from emostudy.atomic import atomic_write_text
from emostudy.errors import UsageError

__all__ = ["register"]


def _database_url(args: argparse.Namespace, must_exist: bool = False) -> str:
    from study_app import db

    url = args.database or os.environ.get("EMOSTUDY_DATABASE_URL")
    if url is None:
        instance = Path(args.instance).resolve()
        if must_exist and not (instance / "emostudy.sqlite").exists():
            raise UsageError(f"no study database in {instance} (give --instance or --database)")
        instance.mkdir(parents=True, exist_ok=True)
        url = db.default_url(instance)
    return url


def _engine(url: str):
    """An engine that has answered once, or a UsageError saying why it cannot."""
    import sqlalchemy as sa

    from study_app import db

    try:
        engine = db.make_engine(url)
        with engine.connect() as conn:
            conn.exec_driver_sql(
                "SELECT count(*) FROM sqlite_master" if url.startswith("sqlite") else "SELECT 1"
            )  # a file that is not a database fails here
    except (sa.exc.ArgumentError, sa.exc.DatabaseError, ImportError) as exc:
        shown = url.split("@")[-1]  # never print a password
        raise UsageError(f"cannot open database {shown}: {str(exc).splitlines()[0]}") from None
    return engine


def cmd_serve(args: argparse.Namespace) -> int:
    from study_app.app import create_app
    from study_app.server import check_port_free, serve

    try:
        check_port_free(args.host, args.port)
    except OSError as exc:
        raise UsageError(f"cannot serve: {exc.strerror}") from None
    app = create_app(
        args.protocol,
        args.stimuli,
        database_url=_database_url(args),
        instance_path=args.instance,
        seed=args.seed,
    )
    store = app.extensions["emostudy"].stimuli
    if not store.ready:
        print(f"warning: sessions cannot start: {store.problem}", file=sys.stderr)
    print(
        f"emostudy: serving {app.extensions['emostudy'].protocol.id} on "
        f"http://{args.host}:{args.port}/ (experimenters: /admin/)",
        flush=True,
    )
    workers = args.workers or (
        len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    )
    serve(app, args.host, args.port, workers=workers, threads=args.threads)
    return 0


def cmd_add_user(args: argparse.Namespace) -> int:
    from study_app import db
    from study_app.admin import add_user

    if args.password_stdin:
        password = sys.stdin.readline().rstrip("\n")
    else:
        password = getpass.getpass(f"password for {args.name}: ")
        if getpass.getpass("again: ") != password:
            raise UsageError("the two passwords differ")
    engine = _engine(_database_url(args))
    db.create_tables(engine)
    try:
        add_user(engine, args.name, password)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    print(f"experimenter {args.name!r} can now log in at /admin/")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    import sqlalchemy as sa

    from emostudy.protocol import load_protocol
    from study_app.export import raw_csv, wide_csv

    protocol = load_protocol(args.protocol) if args.protocol else None
    engine = _engine(_database_url(args, must_exist=True))
    if args.wide and protocol is None:
        raise UsageError("--wide needs --protocol (its measures define the columns)")
    try:
        text = wide_csv(engine, protocol) if args.wide else raw_csv(engine, protocol)
    except sa.exc.DatabaseError as exc:
        raise UsageError(f"cannot read the study database: {str(exc).splitlines()[0]}") from None
    try:
        atomic_write_text(args.out, text)
    except OSError as exc:
        raise UsageError(f"cannot write {args.out}: {exc.strerror or exc}") from None
    print(f"wrote {text.count(chr(10)) - 1} rows to {args.out}")
    return 0


def cmd_bots(args: argparse.Namespace) -> int:
    from emostudy.progress import tqdm_progress
    from study_app.bot_http import check_url
    from study_app.bots import load_policy, run_bots, timing_summary

    check_url(args.url)
    if args.cafile and not Path(args.cafile).is_file():
        raise UsageError(f"--cafile {args.cafile}: no such file")
    if not 0 <= args.inattentive <= 1:
        raise UsageError(f"--inattentive {args.inattentive}: a share between 0 and 1")
    catch = None
    if args.protocol:
        from emostudy.protocol import load_protocol
        from study_app.bots import catch_answers

        catch = catch_answers(load_protocol(args.protocol))
    policy = load_policy(args.policy, args.seed)
    results = run_bots(
        args.url,
        args.n,
        args.seed,
        policy,
        concurrency=args.concurrency,
        think_s=(0.0, args.think),
        progress=tqdm_progress(leave=True),
        cafile=args.cafile,
        platform=args.platform,
        catch=catch,
        inattentive=args.inattentive,
    )
    failed = [r for r in results if r.error]
    screened = [r for r in results if not r.error and not r.completion_code and r.left_to]
    n_ack = sum(len(r.acknowledged) for r in results)
    print(
        f"{len(results) - len(failed) - len(screened)} of {len(results)} bots completed"
        f"{f', {len(screened)} screened out' if screened else ''}; "
        f"{n_ack} answers acknowledged; {timing_summary(results, policy)}"
    )
    for r in failed:
        print(f"bot {r.number}: {r.error}", file=sys.stderr)
    return 1 if failed else 0


def register(sub: argparse._SubParsersAction) -> None:
    def instance(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--instance",
            default=os.environ.get("EMOSTUDY_INSTANCE", "instance"),
            help="folder for the SQLite database and the secret key",
        )
        p.add_argument(
            "--database",
            help="SQLAlchemy URL (default: EMOSTUDY_DATABASE_URL, "
            "else SQLite in the instance folder)",
        )

    p = sub.add_parser("serve", help="run the study's lab sessions (gunicorn WSGI server)")
    p.add_argument("--protocol", required=True)
    p.add_argument("--stimuli", help="built stimulus folder with manifest.json")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=5000)
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="processes (default: one per core; SQLite or PostgreSQL)",
    )
    p.add_argument(
        "--threads",
        type=int,
        default=16,
        help="threads per worker (a slow client holds one for at most 5 s)",
    )
    p.add_argument("--seed", type=int, default=0, help="study seed for trial orders")
    instance(p)
    p.set_defaults(func=cmd_serve)

    p = sub.add_parser("admin", help="experimenter accounts")
    asub = p.add_subparsers(dest="admin_command", required=True, metavar="ACTION")
    q = asub.add_parser("add-user", help="add an experimenter (or reset their password)")
    q.add_argument("name")
    q.add_argument(
        "--password-stdin",
        action="store_true",
        help="read the password from standard input (for scripts)",
    )
    instance(q)
    q.set_defaults(func=cmd_add_user)

    p = sub.add_parser("export", help="the raw trial CSV (or the wide CSV) from a database")
    p.add_argument("--out", required=True)
    p.add_argument("--protocol", help="check the export against this protocol")
    p.add_argument("--wide", action="store_true", help="one row per participant instead")
    instance(p)
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("bots", help="simulated participants that take the study over HTTP")
    p.add_argument(
        "--url", default="http://127.0.0.1:5000", help="the study's address, http:// or https://"
    )
    p.add_argument(
        "--cafile", help="for https: trust this CA certificate (PEM) beside the system's"
    )
    p.add_argument(
        "--platform",
        choices=("prolific", "mturk", "sona"),
        help="enter as participants recruited there (the platform's ids in the URL)",
    )
    p.add_argument("--n", type=int, default=24)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--policy",
        default="random",
        help="random, perceiving (judges the stimuli with the observer model), "
        "module:function, or a Python file (see study_app/bots.py)",
    )
    p.add_argument("--concurrency", type=int, help="bots at a time (default: all)")
    p.add_argument("--think", type=float, default=0.0, help="max seconds of thought per trial")
    p.add_argument(
        "--protocol", help="the study's protocol: bots then follow its catch trials' instructions"
    )
    p.add_argument(
        "--inattentive",
        type=float,
        default=0.0,
        help="share of bots that ignore catch trials' instructions (default 0)",
    )
    p.set_defaults(func=cmd_bots)
