"""A participant recruited on Prolific, in Debian's Chromium (headless, driven by Playwright):
the entry URL with the platform's ids, the device check, catch trials that screen out, and
the way back to the platform."""

from __future__ import annotations

import json
import time

import pytest
import sqlalchemy as sa
from apphelpers import NEEDS_A_TAP, trial_index, wait_until_playing_or_failed

from study_app import db
from study_app.server import ServerProcess

pytestmark = pytest.mark.browser

PROLIFIC_DONE = "https://app.prolific.com/submissions/complete?cc={code}"
PROLIFIC_OUT = "https://app.prolific.com/submissions/complete?cc=SCREENED"


@pytest.fixture
def prolific_server(tmp_path, cards):
    """The small protocol recruited on Prolific, with two catch trials that screen out and a
    device check (a window of at least 1024x600, and the practice clip plays)."""
    import yaml
    from apphelpers import write_small_protocol

    spec = yaml.safe_load(write_small_protocol(tmp_path).read_text())
    spec["recruitment"] = {
        "platform": "prolific",
        "completion_url": PROLIFIC_DONE,
        "screenout_url": PROLIFIC_OUT,
    }
    spec["quality"] = {
        "min_rt_ms": 100,
        "on_catch_failure": "screen_out",
        "max_catch_failures": 0,
        "device": {"min_width": 1024, "min_height": 600, "video": True},
        "catch_trials": [
            {
                "id": "catch_surprise",
                "character": "nova",
                "method": "interpolation",
                "emotion": "happiness",
                "answer": {"response_expression": "surprise", "intensity": 7},
                "instruction": {
                    "en": "Whatever the face shows, choose Surprise and intensity 7.",
                    "zh": "无论这张脸表现什么，请选择“惊讶”和强度 7。",
                },
            },
            {
                "id": "catch_neutral",
                "character": "tess",
                "method": "baseline",
                "emotion": "neutral",
                "answer": {"response_expression": "neutral"},
                "instruction": {"en": "Choose Neutral.", "zh": "请选择“中性”。"},
            },
        ],
    }
    path = tmp_path / "prolific.yaml"
    path.write_text(yaml.safe_dump(spec, allow_unicode=True, sort_keys=False))
    instance = tmp_path / "instance"
    with ServerProcess(
        ["--protocol", str(path), "--stimuli", str(cards)],
        instance=instance,
        log=tmp_path / "server.log",
    ) as srv:
        srv.instance = instance
        yield srv


def _platform_page(context) -> tuple:
    """A page whose visits to Prolific (offline here) are answered locally; the URLs asked."""
    page = context.new_page()
    visited: list[str] = []

    def fulfil(route):
        visited.append(route.request.url)
        route.fulfill(status=200, content_type="text/html", body="<p id=prolific>Prolific</p>")

    page.route("https://app.prolific.com/**", fulfil)
    return page, visited


def test_a_prolific_participant_end_to_end(prolific_server, browser_context):
    """Entry URL with Prolific ids → device check (the clip really plays) → consent → a
    practice and the trials with two catch trials, answered as instructed, by keyboard →
    back to Prolific with the completion code the database holds."""
    from playwright.sync_api import expect

    page, visited = _platform_page(browser_context())
    pid = "5f1a2b3c4d5e6f7a8b9c0d1e"
    page.goto(f"{prolific_server.url}/?PROLIFIC_PID={pid}&STUDY_ID=s42&SESSION_ID=x7")
    page.keyboard.press("Enter")  # Start
    page.wait_for_url("**/info")
    page.keyboard.press("Enter")  # Next → the device check → consent
    page.wait_for_url("**/consent", timeout=20000)
    page.keyboard.press("Enter")  # I agree
    page.wait_for_url("**/instructions")
    page.keyboard.press("Enter")
    page.wait_for_url("**/trial")
    instructions = []
    while not visited:
        before = trial_index(page)
        if page.locator("video#media").count():
            wait_until_playing_or_failed(page)
        keys = "351"
        if page.locator("#instruction").is_visible():
            text = page.locator("#instruction").inner_text()
            instructions.append(text)
            keys = "771" if "Surprise" in text else "131"
        for k in keys:
            page.keyboard.press(k)
        page.keyboard.press("Enter")
        deadline = time.monotonic() + 15
        while not visited and _index_or_none(page) == before:
            assert time.monotonic() < deadline, f"trial {before} was not acknowledged"
            page.wait_for_timeout(50)
    expect(page.locator("#prolific")).to_be_visible()
    assert sorted(instructions) == [  # the app's label, then the protocol's words
        "Attention check: Choose Neutral.",
        "Attention check: Whatever the face shows, choose Surprise and intensity 7.",
    ]
    engine = db.make_engine(db.default_url(prolific_server.instance))
    with engine.connect() as conn:
        (p,) = conn.execute(sa.select(db.participants)).mappings().all()
        catch = conn.execute(
            sa.select(
                db.responses.c.catch_id, db.responses.c.kind, db.responses.c.response_expression
            ).where(db.responses.c.catch_id.is_not(None))
        ).all()
    assert p["state"] == "completed" and p["platform_pid"] == pid
    assert visited == [PROLIFIC_DONE.replace("{code}", p["completion_code"])]
    assert p["n_trials"] == 1 + 14 + 2
    device = json.loads(p["device"])
    assert device["video"] == "played" and device["width"] >= 1024
    assert sorted(c.response_expression for c in catch) == ["neutral", "surprise"]


def _index_or_none(page) -> int | None:
    try:
        return trial_index(page)
    except Exception:  # navigated away (to the platform)
        return None


def test_a_small_window_is_screened_out_at_the_device_check(prolific_server, browser_context):
    page, visited = _platform_page(browser_context())
    page.set_viewport_size({"width": 800, "height": 560})
    page.goto(f"{prolific_server.url}/?PROLIFIC_PID=aaaabbbbccccdddd&STUDY_ID=s&SESSION_ID=t")
    page.click("#start")
    page.click("#next")
    page.wait_for_selector("#prolific", timeout=20000)
    assert visited == [PROLIFIC_OUT]
    engine = db.make_engine(db.default_url(prolific_server.instance))
    with engine.connect() as conn:
        (p,) = conn.execute(sa.select(db.participants)).mappings().all()
    assert p["state"] == "screened_out"
    assert p["screen_out_reason"] == "device check: window 800x560 is smaller than 1024x600"


def test_the_device_check_clip_plays_after_a_tap(prolific_server, browser_context):
    """A browser that starts media only on a tap passes the device check once tapped,
    instead of timing out and being screened out."""
    from playwright.sync_api import expect

    page, visited = _platform_page(browser_context())
    page.add_init_script(NEEDS_A_TAP)
    page.goto(f"{prolific_server.url}/?PROLIFIC_PID=eeeeffff00001111&STUDY_ID=s&SESSION_ID=u")
    page.click("#start")
    page.click("#next")
    expect(page.locator("#play")).to_be_visible(timeout=10000)
    page.click("#play")
    page.wait_for_url("**/consent", timeout=20000)
    page.click("#agree")  # the participant's row starts here
    page.wait_for_url("**/instructions")
    assert visited == []
    engine = db.make_engine(db.default_url(prolific_server.instance))
    with engine.connect() as conn:
        (p,) = conn.execute(sa.select(db.participants)).mappings().all()
    assert json.loads(p["device"])["video"] == "played"


def test_declining_in_the_browser_returns_to_prolific(prolific_server, browser_context):
    """A form posted here that the app redirects to the platform is allowed by the CSP."""
    page, visited = _platform_page(browser_context())
    page.goto(f"{prolific_server.url}/?PROLIFIC_PID=eeeeffff00001111&STUDY_ID=s&SESSION_ID=t")
    page.click("#start")
    page.click("#next")
    page.wait_for_url("**/consent", timeout=20000)
    page.click("#decline")
    page.wait_for_selector("#prolific", timeout=20000)
    assert visited == [PROLIFIC_OUT]
