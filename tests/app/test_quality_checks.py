"""Attention and quality checks as protocol data: catch trials spread through the order with
their instruction shown, their failing rule (exclude in the analysis, or screen out at
once), and the device check before consent."""

from __future__ import annotations

import csv
import io
import json

import pytest
import sqlalchemy as sa
import yaml
from apphelpers import page, submit
from conftest import PROTOCOL

from analysis.measures import catch_results, trial_scores
from analysis.plan import exclusions
from emostudy.protocol import ProtocolError, load_protocol
from emostudy.rawcsv import read_raw_csv
from study_app import db
from study_app.design import with_catch_trials
from study_app.export import raw_csv

DONE = "https://app.prolific.com/submissions/complete?cc={code}"
OUT = "https://app.prolific.com/submissions/complete?cc=SCREENED"
ENTRY = "/?PROLIFIC_PID=5f1a2b3c4d5e6f7a8b9c0d1e&STUDY_ID=study42&SESSION_ID=sess7"
SURPRISE_7 = {
    "en": "Attention check: whatever this face shows, choose Surprise and intensity 7.",
    "zh": "注意力检查：无论这张脸表现什么，请选择“惊讶”和强度 7。",
}
NEUTRAL = {"en": "Attention check: choose Neutral.", "zh": "注意力检查：请选择“中性”。"}


def online_spec(on_fail: str = "exclude", device: dict | None = None) -> dict:
    spec = yaml.safe_load(PROTOCOL.read_text())
    spec["recruitment"] = {"platform": "prolific", "completion_url": DONE, "screenout_url": OUT}
    spec["quality"] = {
        "min_rt_ms": 200,
        "max_rt_ms": 60000,
        "catch_trials": [
            {
                "id": "catch_surprise",
                "character": "nova",
                "method": "interpolation",
                "emotion": "sadness",
                "instruction": SURPRISE_7,
                "answer": {"response_expression": "surprise", "intensity": 7},
            },
            {
                "id": "catch_neutral",
                "character": "tess",
                "method": "baseline",
                "emotion": "anger",
                "instruction": NEUTRAL,
                "answer": {"response_expression": "neutral"},
            },
        ],
        "max_catch_failures": 0,
        "on_catch_failure": on_fail,
    }
    if device is not None:
        spec["quality"]["device"] = device
    return spec


def write(spec: dict, folder) -> object:
    path = folder / "online.yaml"
    path.write_text(yaml.safe_dump(spec, allow_unicode=True, sort_keys=False))
    return path


def make(spec, cards, tmp_path):
    from study_app import create_app

    return create_app(
        load_protocol(write(spec, tmp_path)),
        cards,
        database_url=f"sqlite:///{tmp_path / 'study.sqlite'}",
        instance_path=tmp_path / "instance",
    )


def start(client) -> dict:
    """Entry URL → info → consent (agree) → the practice trial page's form token and trial."""
    page(client.get(ENTRY))
    form = page(client.get("/consent"))
    instr = page(
        client.post(
            "/consent",
            data={"csrf_token": form.hidden["csrf_token"], "decision": "agree"},
            follow_redirects=True,
        )
    )
    first = page(client.get(instr.links["begin"]))
    return {"token": first.hidden["csrf_token"], "trial": first.trial}


def run_session(client, follow: bool = True) -> list[dict]:
    """Answer every trial: catch trials as instructed (``follow``) or not, until the study
    says done; the acks (the form token in the first)."""
    s = start(client)
    trial, acks = s["trial"], []
    while trial is not None:
        kw = {"expression": "anger", "intensity": 5}
        if trial["instruction"] and follow:
            kw = (
                {"expression": "surprise", "intensity": 7}
                if "Surprise" in trial["instruction"]
                else {"expression": "neutral"}
            )
        resp = submit(client, s["token"], trial, **kw)
        assert resp.status_code == 200, resp.get_json()
        acks.append({**resp.get_json(), "instruction": trial["instruction"], "token": s["token"]})
        trial = acks[-1]["next"]
    return acks


# -- the protocol ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "change, message",
    [
        (
            lambda q: q["catch_trials"][0]["answer"].update(intensity=9),
            "answer intensity=9 is not a possible answer",
        ),
        (
            lambda q: q["catch_trials"][0]["answer"].update(response_expression="joy"),
            "answer response_expression='joy'",
        ),
        (lambda q: q["catch_trials"][1].update(character="zed"), "unknown character"),
        (lambda q: q["catch_trials"][1].update(id="catch_surprise"), "ids must be unique"),
        (lambda q: q.update(on_catch_failure="warn"), "on_catch_failure"),
        (lambda q: q.update(device={"min_width": -1}), "min_width"),
    ],
)
def test_bad_quality_rules_are_refused_by_name(tmp_path, change, message):
    spec = online_spec()
    change(spec["quality"])
    with pytest.raises(ProtocolError, match=message) as err:
        load_protocol(write(spec, tmp_path))
    assert "online.yaml" in str(err.value)


def test_catch_trials_are_spread_never_first_or_last_and_seeded(tmp_path):
    protocol = load_protocol(write(online_spec(), tmp_path))
    measured = protocol.trials("video")
    catch = [protocol.catch_trial("video", c) for c in protocol.quality.catch_trials]
    orders = {seed: with_catch_trials(measured, catch, seed) for seed in range(50)}
    for order in orders.values():
        places = [i for i, t in enumerate(order) if t.catch_id]
        assert len(order) == 93 and len(places) == 2
        assert places[0] > 0 and places[-1] < len(order) - 1
        # each in its own third of the session, give or take a quarter of one
        assert 0.17 * 93 < places[0] < 0.5 * 93 < places[1] < 0.84 * 93
        assert [t for t in order if not t.catch_id] == measured
    assert with_catch_trials(measured, catch, 7) == orders[7]
    assert len({tuple(i for i, t in enumerate(o) if t.catch_id) for o in orders.values()}) > 10


# -- the app --------------------------------------------------------------------------------


def test_catch_trials_show_their_instruction_and_are_exported(cards, tmp_path):
    spec = online_spec()
    app = make(spec, cards, tmp_path)
    client = app.test_client()
    acks = run_session(client, follow=True)
    assert acks[-1]["done"] and acks[-1]["done_url"].endswith("/done")
    shown = [a["instruction"] for a in acks if a["instruction"]]
    assert sorted(shown) == sorted([SURPRISE_7["en"], NEUTRAL["en"]])
    state = app.extensions["emostudy"]
    text = raw_csv(state.engine, state.protocol)
    rows = list(csv.DictReader(io.StringIO(text)))
    assert len(rows) == 1 + 91 + 2
    catch = [r for r in rows if r["catch_id"]]
    assert sorted(r["catch_id"] for r in catch) == ["catch_neutral", "catch_surprise"]
    assert {r["stimulus_id"] for r in catch} == {
        "nova-interpolation-sadness-a02-" + rows[0]["media"],
        "tess-baseline-anger-a04-" + rows[0]["media"],
    }
    # The analysis reads them as passed, and measures none of them.
    path = tmp_path / "raw.csv"
    path.write_text(text)
    raw = read_raw_csv(path, state.protocol)
    assert catch_results(raw, state.protocol)["passed"].tolist() == [True, True]
    assert len(trial_scores(raw, state.protocol)) == 91


def test_failing_a_catch_trial_excludes_in_the_analysis(cards, tmp_path):
    app = make(online_spec("exclude"), cards, tmp_path)
    acks = run_session(app.test_client(), follow=False)
    assert acks[-1]["done"] and acks[-1]["done_url"].endswith("/done")  # finishes, paid
    state = app.extensions["emostudy"]
    path = tmp_path / "raw.csv"
    path.write_text(raw_csv(state.engine, state.protocol))
    raw = read_raw_csv(path, state.protocol)
    out = exclusions(
        trial_scores(raw, state.protocol), state.protocol, catch_results(raw, state.protocol)
    )
    (reason,) = out["reason"]
    assert reason == (
        "failed 2 of 2 catch trials (catch_surprise, catch_neutral; 0 allowed)"
    ) or reason == ("failed 2 of 2 catch trials (catch_neutral, catch_surprise; 0 allowed)")


def test_failing_a_catch_trial_screens_out_at_once(cards, tmp_path):
    app = make(online_spec("screen_out"), cards, tmp_path)
    client = app.test_client()
    acks = run_session(client, follow=False)
    last = acks[-1]
    assert last["done"] and last["done_url"].endswith("/screened-out")
    assert last["instruction"] is not None and last["stored"]  # the failed check is kept
    resp = client.get("/screened-out")
    assert resp.status_code == 302 and resp.headers["Location"] == OUT
    assert client.get("/trial").headers["Location"].endswith("/screened-out")
    assert client.get("/done").status_code == 302 and client.get("/done").headers[
        "Location"
    ].endswith("/")  # no completion code
    state = app.extensions["emostudy"]
    with state.engine.connect() as conn:
        (p,) = conn.execute(sa.select(db.participants)).mappings().all()
    assert p["state"] == "screened_out" and p["completion_code"] is None
    assert p["screen_out_reason"].startswith("failed 1 of 1 catch trials")
    assert p["next_index"] == len(acks)
    # An answer to the next trial is refused: the session is closed.
    resp = client.post(
        "/trial",
        data={
            "csrf_token": last["token"],
            "trial_index": str(len(acks)),
            "response_expression": "anger",
            "intensity": "5",
            "appeal": "4",
            "rt_ms": "900",
        },
        headers={"Accept": "application/json"},
    )
    assert resp.status_code == 409
    # The same Prolific id coming back lands on the screen-out again, not a new session.
    again = app.test_client()
    page(again.get(ENTRY))
    assert again.get("/consent").headers["Location"].endswith("/screened-out")
    with state.engine.connect() as conn:
        assert conn.execute(sa.select(sa.func.count()).select_from(db.participants)).scalar() == 1


def test_passing_the_catch_trials_finishes_with_the_code(cards, tmp_path):
    app = make(online_spec("screen_out"), cards, tmp_path)
    client = app.test_client()
    acks = run_session(client, follow=True)
    assert len(acks) == 94 and acks[-1]["done_url"].endswith("/done")
    assert client.get("/done").headers["Location"].startswith(DONE.split("{")[0])


DEVICE = {"min_width": 1024, "min_height": 600, "video": True}


def _check_page(client):
    page(client.get(ENTRY))
    resp = client.get("/consent")
    assert resp.status_code == 302 and resp.headers["Location"].endswith("/check")
    return page(client.get("/check"))


def test_the_device_check_comes_before_consent_and_plays_a_study_clip(cards, tmp_path):
    app = make(online_spec(device=DEVICE), cards, tmp_path)
    client = app.test_client()
    check = _check_page(client)
    html = client.get("/check").get_data(as_text=True)
    src = html.split('id="check-video" src="', 1)[1].split('"', 1)[0]
    clip = client.get(src)
    assert clip.status_code == 200 and clip.mimetype == "video/mp4"
    # Before consent that clip is the only stimulus served.
    store = app.extensions["emostudy"].stimuli
    other = store.key("nova-baseline-anger-a02-video")
    assert client.get(f"/stimulus/{other}").status_code == 404
    # Consent cannot be posted around the check.
    token = check.hidden["csrf_token"]
    resp = client.post("/consent", data={"csrf_token": token, "decision": "agree"})
    assert resp.status_code == 409
    resp = client.post(
        "/check", data={"csrf_token": token, "width": "1280", "height": "800", "video": "played"}
    )
    assert resp.status_code == 302 and resp.headers["Location"].endswith("/consent")
    form = page(client.get("/consent"))
    client.post("/consent", data={"csrf_token": form.hidden["csrf_token"], "decision": "agree"})
    with app.extensions["emostudy"].engine.connect() as conn:
        (p,) = conn.execute(sa.select(db.participants)).mappings().all()
    assert p["state"] == "active"
    assert json.loads(p["device"]) == {"width": 1280, "height": 800, "video": "played"}


@pytest.mark.parametrize(
    "width, height, video, why",
    [
        ("800", "600", "played", "window 800x600 is smaller than 1024x600"),
        ("1280", "800", "failed", "the study's video did not play (failed)"),
        ("1280", "800", "timeout", "the study's video did not play (timeout)"),
    ],
)
def test_a_failed_device_check_screens_out(cards, tmp_path, width, height, video, why):
    app = make(online_spec(device=DEVICE), cards, tmp_path)
    client = app.test_client()
    check = _check_page(client)
    resp = client.post(
        "/check",
        data={
            "csrf_token": check.hidden["csrf_token"],
            "width": width,
            "height": height,
            "video": video,
        },
        follow_redirects=False,
    )
    assert resp.status_code == 302 and resp.headers["Location"].endswith("/screened-out")
    resp = client.get("/screened-out")
    assert resp.status_code == 302 and resp.headers["Location"] == OUT
    with app.extensions["emostudy"].engine.connect() as conn:
        (p,) = conn.execute(sa.select(db.participants)).mappings().all()
    assert p["state"] == "screened_out" and p["screen_out_reason"] == "device check: " + why
    assert p["platform_pid"] == "5f1a2b3c4d5e6f7a8b9c0d1e"
    from study_app.admin import overview

    with app.test_request_context():
        data = overview()
    assert data["screened_out"] == 1
    assert data["participants"][0]["screen_out_reason"] == "device check: " + why
    assert all(n["active"] == n["completed"] == 0 for n in data["balance"].values())
    assert client.get("/consent").headers["Location"].endswith("/screened-out")


def test_without_a_screenout_url_the_page_says_so(cards, tmp_path):
    spec = online_spec(device=DEVICE)
    spec["recruitment"] = {"platform": "none"}
    app = make(spec, cards, tmp_path)
    client = app.test_client()
    page(client.get("/"))
    check = page(client.get("/check"))
    resp = client.post(
        "/check",
        data={
            "csrf_token": check.hidden["csrf_token"],
            "width": "320",
            "height": "560",
            "video": "played",
        },
        follow_redirects=True,
    )
    assert resp.status_code == 200
    assert "window 320x560 is smaller than 1024x600" in resp.get_data(as_text=True)


@pytest.mark.parametrize(
    "field, value",
    [("width", "²"), ("width", "1" * 12), ("height", "-5"), ("video", "maybe"), ("video", "")],
)
def test_device_check_fields_are_validated(cards, tmp_path, field, value):
    app = make(online_spec(device=DEVICE), cards, tmp_path)
    client = app.test_client()
    check = _check_page(client)
    form = {
        "csrf_token": check.hidden["csrf_token"],
        "width": "1280",
        "height": "800",
        "video": "played",
        field: value,
    }
    resp = client.post("/check", data=form, headers={"Accept": "application/json"})
    assert resp.status_code == 400
    assert f"field '{field}'" in resp.get_json()["error"]
    with app.extensions["emostudy"].engine.connect() as conn:
        assert conn.execute(sa.select(sa.func.count()).select_from(db.participants)).scalar() == 0


@pytest.mark.slow
def test_bots_through_a_real_server_screened_out_by_the_checks(cards, tmp_path):
    """Through the HTTP server: attentive bots finish with codes, inattentive ones are sent to
    the screen-out URL at their first catch trial, a bot with a small window at the check."""
    from study_app.bots import Bot, RandomPolicy, catch_answers, platform_entry, run_bots
    from study_app.server import ServerProcess

    spec = online_spec("screen_out", device=DEVICE)
    path = write(spec, tmp_path)
    catch = catch_answers(load_protocol(path))
    instance = tmp_path / "instance"
    with ServerProcess(
        ["--protocol", str(path), "--stimuli", str(cards)],
        instance=instance,
        log=tmp_path / "server.log",
    ) as srv:
        results = run_bots(srv.url, 4, seed=3, platform="prolific", catch=catch, inattentive=0.5)
        small = Bot(
            srv.url,
            RandomPolicy(),
            99,
            entry=platform_entry("prolific", 99),
            device=(640, 480, "played"),
        ).run()
    assert [r.error for r in results] == [None] * 4
    finished = [r for r in results if r.completion_code]
    out = [r for r in results if not r.completion_code]
    assert len(finished) == 2 and len(out) == 2
    assert all(r.left_to == DONE.replace("{code}", r.completion_code) for r in finished)
    assert all(r.left_to == OUT for r in out)
    assert all(len(r.acknowledged) < 94 for r in out)
    assert small.error is None and small.left_to == OUT and not small.acknowledged
    engine = db.make_engine(db.default_url(instance))
    with engine.connect() as conn:
        states = sorted(conn.execute(sa.select(db.participants.c.state)).scalars())
    assert states == ["completed", "completed", "screened_out", "screened_out", "screened_out"]


def test_forms_may_end_on_the_platform_and_nowhere_else(cards, tmp_path):
    """Browsers apply the CSP's form-action to a form's redirect, so the platform's origin
    is allowed there (the device check and declining end on it); nothing else is added."""
    app = make(online_spec(device=DEVICE), cards, tmp_path)
    csp = app.test_client().get("/").headers["Content-Security-Policy"]
    assert csp.endswith("form-action 'self' https://app.prolific.com")


@pytest.mark.parametrize(
    "url",
    [
        "https://evil.example;script-src *",
        "https://a.example'unsafe-inline'/x",
        "http://plain.example/",
    ],
)
def test_return_urls_cannot_smuggle_policy(tmp_path, url):
    spec = online_spec()
    spec["recruitment"]["screenout_url"] = url
    with pytest.raises(ProtocolError, match="screenout_url"):
        load_protocol(write(spec, tmp_path))
