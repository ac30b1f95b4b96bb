"""Online recruitment: the platform's ids from the entry URL are stored, exported and shown,
a returning participant resumes, and the platform gets its participant back (completion
code, or screen-out on declining)."""

from __future__ import annotations

import csv
import io

import pytest
import yaml
from apphelpers import complete, consent, page
from conftest import PROTOCOL

from emostudy.protocol import load_protocol
from study_app.export import raw_csv, wide_csv

DONE = "https://app.prolific.com/submissions/complete?cc={code}"
OUT = "https://app.prolific.com/submissions/complete?cc=SCREENED"
ENTRY = "/?PROLIFIC_PID=5f1a2b3c4d5e6f7a8b9c0d1e&STUDY_ID=study42&SESSION_ID=sess7"


@pytest.fixture
def prolific(tmp_path):
    spec = yaml.safe_load(PROTOCOL.read_text())
    spec["recruitment"] = {"platform": "prolific", "completion_url": DONE, "screenout_url": OUT}
    path = tmp_path / "online.yaml"
    path.write_text(yaml.safe_dump(spec, allow_unicode=True, sort_keys=False))
    return load_protocol(path)


@pytest.fixture
def app(prolific, cards, tmp_path):
    from study_app import create_app

    return create_app(
        prolific,
        cards,
        database_url=f"sqlite:///{tmp_path / 'study.sqlite'}",
        instance_path=tmp_path / "instance",
    )


def test_a_prolific_participant_from_entry_to_the_completion_redirect(app, prolific):
    client = app.test_client()
    assert client.get(ENTRY).status_code == 200
    _, acks = complete(client)
    assert acks[-1]["done"]
    done = client.get("/done")
    assert done.status_code == 302
    code = done.headers["Location"].rsplit("cc=", 1)[1]
    assert done.headers["Location"] == DONE.replace("{code}", code) and len(code) == 8
    state = app.extensions["emostudy"]
    rows = list(csv.DictReader(io.StringIO(raw_csv(state.engine, prolific))))
    assert {r["PROLIFIC_PID"] for r in rows} == {"5f1a2b3c4d5e6f7a8b9c0d1e"}
    assert {(r["STUDY_ID"], r["SESSION_ID"]) for r in rows} == {("study42", "sess7")}
    wide = list(csv.DictReader(io.StringIO(wide_csv(state.engine, prolific))))
    assert wide[0]["PROLIFIC_PID"] == "5f1a2b3c4d5e6f7a8b9c0d1e"
    assert list(wide[0])[:2] == ["participant_id", "PROLIFIC_PID"]
    from study_app.admin import overview

    with app.test_request_context():
        (person,) = overview()["participants"]
    assert person["platform_ids"]["PROLIFIC_PID"] == "5f1a2b3c4d5e6f7a8b9c0d1e"


def test_an_export_without_the_protocol_keeps_the_platform_ids(app, tmp_path, capsys):
    """``emostudy export`` without ``--protocol`` names the ids the database stored instead
    of dropping them."""
    from emostudy.cli import main

    client = app.test_client()
    assert client.get(ENTRY).status_code == 200
    complete(client)
    url = str(app.extensions["emostudy"].engine.url)
    out = tmp_path / "raw.csv"
    assert main(["export", "--database", url, "--out", str(out)]) == 0
    rows = list(csv.DictReader(io.StringIO(out.read_text())))
    assert set(list(rows[0])[-3:]) == {"PROLIFIC_PID", "STUDY_ID", "SESSION_ID"}
    assert {(r["PROLIFIC_PID"], r["SESSION_ID"]) for r in rows} == {
        ("5f1a2b3c4d5e6f7a8b9c0d1e", "sess7")
    }


def test_the_same_platform_id_resumes_its_session(app):
    first = app.test_client()
    assert first.get(ENTRY).status_code == 200
    complete(first, n=3)
    again = app.test_client()  # another browser, no cookie
    assert again.get(ENTRY).status_code == 200
    resumed = again.get("/consent")
    assert resumed.status_code == 302 and resumed.headers["Location"].endswith("/trial")
    trial = page(again.get("/trial"))
    assert trial.trial["index"] == 3  # where the first browser stopped
    import sqlalchemy as sa

    from study_app import db

    with app.extensions["emostudy"].engine.connect() as conn:
        assert conn.execute(sa.select(sa.func.count()).select_from(db.participants)).scalar() == 1


@pytest.mark.parametrize(
    "query", ["PROLIFIC_PID=%3Cscript%3E", "STUDY_ID=" + "x" * 65, "SESSION_ID=a%20b"]
)
def test_platform_ids_are_validated(app, query):
    resp = app.test_client().get("/?" + query)
    assert resp.status_code == 400
    assert query.split("=")[0] in resp.get_data(as_text=True)


def test_declining_returns_to_the_platform(app):
    client = app.test_client()
    client.get(ENTRY)
    welcome = page(client.get("/"))
    info = page(client.get(welcome.links["start"]))
    form = page(client.get(info.links["next"]))
    resp = client.post(
        "/consent", data={"csrf_token": form.hidden["csrf_token"], "decision": "decline"}
    )
    assert resp.status_code == 302 and resp.headers["Location"] == OUT


def test_a_protocol_without_a_platform_ignores_the_parameters(make_app):
    app = make_app()
    client = app.test_client()
    assert client.get(ENTRY).status_code == 200
    consent(client)
    state = app.extensions["emostudy"]
    assert "PROLIFIC_PID" not in raw_csv(state.engine, state.protocol).splitlines()[0]


def test_recruitment_needs_a_completion_url(tmp_path):
    from emostudy.protocol import ProtocolError

    spec = yaml.safe_load(PROTOCOL.read_text())
    spec["recruitment"] = {"platform": "mturk"}
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    with pytest.raises(ProtocolError, match="recruitment on mturk needs a completion_url"):
        load_protocol(path)


@pytest.mark.slow
def test_bots_recruited_on_prolific_through_a_real_server(prolific, cards, tmp_path):
    """Bots enter with Prolific ids, finish, and are sent back with their completion code;
    the export carries each bot's ids, and the codes match the database's."""
    import sqlalchemy as sa

    from study_app import db
    from study_app.bots import run_bots
    from study_app.server import ServerProcess

    protocol_file = tmp_path / "online.yaml"
    spec = yaml.safe_load(PROTOCOL.read_text())
    spec["recruitment"] = {"platform": "prolific", "completion_url": DONE, "screenout_url": OUT}
    protocol_file.write_text(yaml.safe_dump(spec, allow_unicode=True, sort_keys=False))
    instance = tmp_path / "instance"
    with ServerProcess(
        ["--protocol", str(protocol_file), "--stimuli", str(cards)],
        instance=instance,
        log=tmp_path / "server.log",
    ) as srv:
        results = run_bots(srv.url, 4, seed=2, platform="prolific")
    assert [r.error for r in results] == [None] * 4
    assert all(r.left_to == DONE.replace("{code}", r.completion_code) for r in results)
    engine = db.make_engine(db.default_url(instance))
    with engine.connect() as conn:
        codes = set(conn.execute(sa.select(db.participants.c.completion_code)).scalars())
    assert {r.completion_code for r in results} == codes
    rows = list(csv.DictReader(io.StringIO(raw_csv(engine, prolific))))
    assert len({r["PROLIFIC_PID"] for r in rows}) == 4 and all(
        len(r["PROLIFIC_PID"]) == 24 for r in rows
    )
