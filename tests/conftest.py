from __future__ import annotations

import json
import os
from pathlib import Path

import pandas as pd
import pytest
from hypothesis import HealthCheck, settings

from emostudy.chromium import CHROMIUM, launch_chromium  # noqa: F401 (the tests' import)

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
REFS = SHARED / "stats-refs"
PROTOCOL = ROOT / "protocols" / "mm23.yaml"
LLF_FIXTURE = SHARED / "fixtures" / "livelinkface" / "MySlate_3_Jason_Millers_iPhone.csv"


# The fuzzers over hostile files (tests/*/test_hostile_*.py): bounded, and the same examples
# on every run (a failure reproduces).
FUZZ = settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)


def need_chromium() -> None:
    """Skip (fail on CI) when Debian's Chromium is missing."""
    if not os.path.exists(CHROMIUM):
        msg = f"{CHROMIUM} is missing (make sysdeps installs Debian's chromium)"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)


@pytest.fixture
def browser_context(tmp_path):
    """``new_context()`` → a fresh headless Chromium context (1280 × 900)."""
    need_chromium()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:

        def new_context():
            profile = tmp_path / f"profile-{len(list(tmp_path.glob('profile-*')))}"
            return launch_chromium(pw, profile, viewport={"width": 1280, "height": 900})

        yield new_context


def _need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(
            f"{path} is absent: these tests read the shared reference files from "
            "../shared beside the project (CI has them)"
        )
    return path


@pytest.fixture
def ref():
    """ref(case) -> (data, json) for a case of ../shared/stats-refs."""

    def load(case: str):
        _need(REFS)
        data = pd.read_csv(REFS / f"{case}.csv")
        return data, json.loads((REFS / f"{case}.json").read_text())

    return load


@pytest.fixture(scope="session")
def mm23():
    from emostudy.protocol import load_protocol

    return load_protocol(PROTOCOL)


# -- study app ----------------------------------------------------------------------------


def _pg_bin(name: str) -> str | None:
    import glob
    import shutil

    found = sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}"))
    return found[-1] if found else shutil.which(name)


@pytest.fixture(scope="session")
def postgres_server():
    """A throw-away PostgreSQL server on 127.0.0.1 for this test session, stopped after it.

    EMOSTUDY_TEST_POSTGRES_URL points the tests at a server of your own instead.
    """
    import os
    import shutil
    import subprocess
    import tempfile

    if os.environ.get("EMOSTUDY_TEST_POSTGRES_URL"):
        yield os.environ["EMOSTUDY_TEST_POSTGRES_URL"]
        return
    initdb, pg_ctl = _pg_bin("initdb"), _pg_bin("pg_ctl")
    if not initdb or not pg_ctl:
        msg = "PostgreSQL is not installed (make sysdeps installs it)"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)
    from study_app.server import free_port

    data = Path(tempfile.mkdtemp(prefix="emostudy-pg-"))
    prefix: list[str] = []
    if os.geteuid() == 0:  # initdb refuses root: run the server as the postgres user
        shutil.chown(data, "postgres")
        prefix = ["runuser", "-u", "postgres", "--"]
    port = free_port()
    subprocess.run(
        [
            *prefix,
            initdb,
            "-D",
            str(data / "db"),
            "-A",
            "trust",
            "-U",
            "emostudy",
            "--no-sync",
            "-E",
            "UTF8",
        ],
        check=True,
        capture_output=True,
    )
    opts = f"-p {port} -k {data} -c listen_addresses=127.0.0.1 -c fsync=off -c max_connections=300"
    subprocess.run(
        [
            *prefix,
            pg_ctl,
            "-D",
            str(data / "db"),
            "-o",
            opts,
            "-l",
            str(data / "log"),
            "-w",
            "-t",
            "60",
            "start",
        ],
        check=True,
        capture_output=True,
    )
    try:
        yield f"postgresql+psycopg://emostudy@127.0.0.1:{port}/postgres"
    finally:
        subprocess.run(
            [*prefix, pg_ctl, "-D", str(data / "db"), "-m", "immediate", "stop"],
            capture_output=True,
        )
        shutil.rmtree(data, ignore_errors=True)


def _fresh_pg_database(server_url: str) -> str:
    import uuid

    import sqlalchemy as sa

    name = "t_" + uuid.uuid4().hex[:12]
    engine = sa.create_engine(server_url, isolation_level="AUTOCOMMIT")
    with engine.connect() as conn:
        conn.execute(sa.text(f"CREATE DATABASE {name}"))
    engine.dispose()
    return server_url.rsplit("/", 1)[0] + "/" + name


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request, tmp_path):
    """The same app tests on SQLite (WAL) and on PostgreSQL."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'study.sqlite'}"
    return _fresh_pg_database(request.getfixturevalue("postgres_server"))


@pytest.fixture(scope="session")
def cards(tmp_path_factory, mm23):
    """Manifest-complete test-card stimuli for mm23, one video deliberately corrupt."""
    from stimuli_gen.render.cards import build_cards

    return build_cards(
        mm23,
        tmp_path_factory.mktemp("stimuli") / "cards",
        size=48,
        frames=12,
        corrupt=[CORRUPT_VIDEO],
    )


CORRUPT_VIDEO = "bruno-baseline-fear-a01-video"


@pytest.fixture
def make_app(tmp_path, mm23, cards):
    from study_app import create_app

    def make(database_url: str | None = None, stimuli=cards, **kw):
        return create_app(
            mm23,
            stimuli,
            database_url=database_url or f"sqlite:///{tmp_path / 'study.sqlite'}",
            instance_path=tmp_path / "instance",
            **kw,
        )

    return make


# -- imported characters (tests/stimuli/test_import*.py) -------------------------------------
@pytest.fixture
def no_library_left():
    # use_library sets an environment variable; each test starts and ends without one, so
    # that no library leaks into the tests of other modules (or their worker processes).
    from stimuli_gen.characters.library import ENV

    os.environ.pop(ENV, None)
    yield
    os.environ.pop(ENV, None)


@pytest.fixture(scope="module")  # per module: a module may train into the library
def heads(tmp_path_factory):
    """Our ARKit-named head as glTF (PascalCase names), VRM 1.0 (``_L``/``_R``) and VRM 0.x
    (facing -Z), imported into one library."""
    from stimuli_gen.characters.importer import import_character
    from stimuli_gen.characters.standard_gltf import arkit_head, save_standard_glb

    root = tmp_path_factory.mktemp("byo")
    files = {}
    for cid, spelling, vrm, ext in (
        ("head41", "pascal", None, "glb"),
        ("head42", "suffix", "1.0", "vrm"),
        ("head43", "camel", "0.x", "vrm"),
    ):
        h = arkit_head(cid[-2:], spelling)
        files[cid] = save_standard_glb(
            h.mesh, root / f"{cid}.{ext}", cid, h.bones, expressions=h.expressions, vrm=vrm
        )
    library = root / "library"
    reports = {
        cid: import_character(f, cid, library, sex="male" if cid == "head41" else "female")
        for cid, f in files.items()
    }
    return root, library, files, reports


def pytest_collection_modifyitems(items) -> None:
    """Mark every test that needs a PostgreSQL server (``-m 'not postgres'`` skips them)."""
    for item in items:
        params = getattr(getattr(item, "callspec", None), "params", {})
        if "postgres_server" in item.fixturenames or params.get("db_url") == "postgresql":
            item.add_marker(pytest.mark.postgres)
