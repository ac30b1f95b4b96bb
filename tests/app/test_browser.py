"""End to end in Debian's Chromium (headless, driven by Playwright): full sessions by keyboard,
a reload that resumes, and a corrupt video that is recorded and does not block."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
import sqlalchemy as sa
from apphelpers import NEEDS_A_TAP, trial_index, wait_until_playing_or_failed
from conftest import CORRUPT_VIDEO

from study_app import db
from study_app.server import ServerProcess

pytestmark = pytest.mark.browser
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def server(tmp_path, cards):
    instance = tmp_path / "instance"
    with ServerProcess(
        ["--protocol", str(ROOT / "protocols" / "mm23.yaml"), "--stimuli", str(cards)],
        instance=instance,
        log=tmp_path / "server.log",
    ) as srv:
        srv.instance = instance
        yield srv


def _answer_by_keyboard(page, keys: str = "351") -> None:
    from playwright.sync_api import expect

    before = trial_index(page)
    if page.locator("video#media").count():
        wait_until_playing_or_failed(page)
    for k in keys:
        page.keyboard.press(k)
    page.keyboard.press("Enter")
    # (Playwright's locator waits, not wait_for_function: the app's CSP forbids eval.)
    if before == 91:
        page.wait_for_url("**/done", timeout=15000)
    else:
        expect(page.locator("input[name=trial_index]")).to_have_value(
            str(before + 1), timeout=15000
        )


def _session(context, url: str, reload_at: int, shot: Path | None = None) -> str:
    page = context.new_page()
    errors: list[str] = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.goto(url + "/")
    page.keyboard.press("Enter")  # Start (focused)
    page.wait_for_url("**/info")
    page.keyboard.press("Enter")  # Next
    page.wait_for_url("**/consent")
    page.keyboard.press("Enter")  # I agree (focused)
    page.wait_for_url("**/instructions")
    page.keyboard.press("Enter")  # Begin the practice trial
    page.wait_for_url("**/trial")
    kind = "video" if page.locator("video#media").count() else "image"
    while page.url.endswith("/trial"):
        if trial_index(page) == reload_at:
            if shot is not None:
                page.screenshot(path=str(shot))
            page.reload()
            page.wait_for_selector("#answer")
            assert trial_index(page) == reload_at  # resumes at the first unanswered trial
        _answer_by_keyboard(page)
    assert page.url.endswith("/done")
    assert len(page.locator("#completion-code").inner_text().strip()) == 8
    # The only console errors allowed are the corrupt video's (and none from the CSP).
    assert not [e for e in errors if "Content Security Policy" in e], errors
    page.close()
    return kind


@pytest.mark.slow
def test_full_sessions_in_both_conditions_by_keyboard(server, browser_context, tmp_path):
    kinds = []
    for i in range(2):
        ctx = browser_context()
        kinds.append(_session(ctx, server.url, reload_at=40 + i, shot=tmp_path / f"trial-{i}.png"))
        ctx.close()
    assert sorted(kinds) == ["image", "video"]  # balanced: one each
    engine = db.make_engine(db.default_url(server.instance))
    with engine.connect() as conn:
        rows = (
            conn.execute(sa.select(db.responses, db.participants.c.condition).join(db.participants))
            .mappings()
            .all()
        )
    assert len(rows) == 2 * 92
    assert all(r["rt_ms"] > 0 for r in rows)
    assert {(r["intensity"], r["appeal"]) for r in rows} == {(5, 1)}
    assert {r["response_expression"] for r in rows} == {"sadness"}
    video = [r for r in rows if r["condition"] == "video"]
    good = [r for r in video if r["stimulus_id"] != CORRUPT_VIDEO]
    assert all("playing@" in (r["playback_events"] or "") for r in good)
    assert all(r["video_started_ms"] is not None and not r["playback_error"] for r in good)
    (bad,) = [r for r in video if r["stimulus_id"] == CORRUPT_VIDEO]
    assert bad["playback_error"] and "error:" in bad["playback_events"]
    image = [r for r in rows if r["condition"] == "image"]
    assert all(r["video_started_ms"] is None and not r["playback_error"] for r in image)


def _to_first_trial(page, url: str) -> None:
    page.goto(url + "/")
    for step in ("info", "consent", "instructions", "trial"):
        page.keyboard.press("Enter")
        page.wait_for_url(f"**/{step}")


def _first_trial_with_script_held(server, browser_context, kind: str, fail_stimuli=False):
    """A page at trial 0 of a session in ``kind``'s condition whose trial.js is held (the
    second item is the held requests); with ``fail_stimuli`` every stimulus request fails
    as on a broken network."""
    for _ in range(2):  # balanced conditions: one of two is ``kind``'s
        page = browser_context().new_page()
        held = []
        page.route("**/static/trial.js*", held.append)  # answered by the test, later
        if fail_stimuli:
            page.route("**/stimulus/**", lambda route: route.abort("connectionreset"))
        page.goto(server.url + "/")
        for step in ("info", "consent", "instructions"):
            page.keyboard.press("Enter")
            page.wait_for_url(f"**/{step}")
        page.keyboard.press("Enter")
        page.wait_for_selector("#media", state="attached")
        if page.locator("video#media" if kind == "video" else "img#media").count():
            return page, held
        page.wait_for_timeout(50)  # the other condition's script is let through
        while held:
            held.pop().continue_()
    pytest.fail(f"no session was in the {kind} condition")


def _hold_until(page, held: list, ready: str) -> None:
    """Keep the page's script held until ``ready`` (JS, on the media element) holds, or for
    2 s when it never does."""
    deadline = time.monotonic() + 2
    while time.monotonic() < deadline and not held:
        page.wait_for_timeout(20)
    while time.monotonic() < deadline and not page.locator("#media").evaluate(ready):
        page.wait_for_timeout(20)
    assert held, "the page never asked for its script"


def _release_when(page, held: list, ready: str) -> None:
    """Let the held script through once ``ready`` holds (or after 2 s)."""
    _hold_until(page, held, ready)
    held.pop().continue_()


def test_the_first_clip_is_timed_when_the_page_script_comes_late(server, browser_context):
    """The page's script arrives after the first clip could have started (a slow network):
    the clip's start is still recorded, because only the script starts a clip. (With the
    video's autoplay attribute, the clip played before the script listened, and its start was
    never recorded: the participant's keys waited for ever.)"""
    page, held = _first_trial_with_script_held(server, browser_context, "video")
    _release_when(page, held, "m => m.currentTime > 0")
    wait_until_playing_or_failed(page, timeout_s=10)
    assert not page.locator("#video-error").is_visible()
    assert int(page.input_value("input[name=video_started_ms]")) >= 0


def test_an_image_is_not_shown_before_the_script_times_it(server, browser_context):
    """An image that loaded before the page's script came stays hidden (its place kept)
    until the script shows it, so that nobody sees it before its RT starts."""
    from playwright.sync_api import expect

    page, held = _first_trial_with_script_held(server, browser_context, "image")
    loaded = "m => m.complete && m.naturalWidth > 0"
    _hold_until(page, held, loaded)
    assert page.locator("#media").evaluate(loaded)
    assert not page.locator("#media").is_visible()
    box = page.locator("#media").bounding_box()
    assert box is not None and box["width"] > 0  # its place is kept
    held.pop().continue_()
    expect(page.locator("#media")).to_be_visible(timeout=10000)


def _responses(server) -> list:
    """The stored answers, in trial order."""
    engine = db.make_engine(db.default_url(server.instance))
    with engine.connect() as conn:
        return (
            conn.execute(sa.select(db.responses).order_by(db.responses.c.trial_index))
            .mappings()
            .all()
        )


def test_images_that_fail_before_the_script_listens_are_recorded(server, browser_context):
    """On a broken network the first image fails before the page's script came, and the
    next one while it was preloaded: both are shown as failed, with the image's wording, and
    stored as playback errors."""
    from playwright.sync_api import expect

    page, held = _first_trial_with_script_held(server, browser_context, "image", fail_stimuli=True)
    _release_when(page, held, "m => m.complete")
    for index in (0, 1):
        expect(page.locator("#video-error")).to_be_visible(timeout=10000)
        assert "image could not be shown" in page.locator("#video-error").inner_text()
        _answer_by_keyboard(page)
        assert trial_index(page) == index + 1
    rows = _responses(server)
    assert [(r["trial_index"], r["playback_error"]) for r in rows] == [(0, True), (1, True)]
    assert all("error:load" in r["playback_events"] for r in rows)


def test_a_clip_the_browser_will_not_start_gets_a_play_button(server, browser_context):
    from playwright.sync_api import expect

    for _ in range(2):  # balanced conditions: one of two is the video's
        page = browser_context().new_page()
        page.add_init_script(NEEDS_A_TAP)
        _to_first_trial(page, server.url)
        if page.locator("video#media").count():
            break
    else:
        pytest.fail("no session was in the video condition")
    for index in (0, 1):  # the first page's clip, then one the script shows
        expect(page.locator("#play")).to_be_visible(timeout=10000)
        assert page.input_value("input[name=video_started_ms]") == ""
        page.click("#play")
        wait_until_playing_or_failed(page, timeout_s=10)
        expect(page.locator("#play")).to_be_hidden()
        _answer_by_keyboard(page)
        assert trial_index(page) == index + 1
    rows = _responses(server)
    assert [r["trial_index"] for r in rows] == [0, 1]
    for r in rows:
        events = r["playback_events"].split(";")
        # (a stall may come between, on a busy machine)
        names = [e.split("@")[0] for e in events if not e.startswith("stall")]
        assert names[:4] == ["play", "play-rejected", "tap", "playing"], events
        assert not r["playback_error"] and r["video_started_ms"] > 0


def test_mouse_answers_and_chinese_on_a_tablet(server, browser_context):
    ctx = browser_context()
    page = ctx.new_page()
    page.set_viewport_size({"width": 768, "height": 1024})  # an iPad in portrait
    page.goto(server.url + "/?lang=zh")
    assert "欢迎" in page.content()
    page.click("#start")
    page.click("#next")
    page.click("#agree")
    page.click("#begin")
    assert "角色表现的是哪种表情" in page.content()
    # Everything to answer fits the tablet's width (no sideways scrolling).
    for sel in (
        "#submit",
        "#q-response_expression label >> nth=-1",
        "#q-appeal label >> nth=-1",
        "#media",
    ):
        box = page.locator(sel).bounding_box()
        assert box is not None and box["x"] >= 0 and box["x"] + box["width"] <= 768, sel
    page.click("#q-response_expression input[value=happiness]")
    page.click("#q-intensity input[value='7']")
    page.click("#q-appeal input[value='2']")
    page.click("#submit")
    from playwright.sync_api import expect

    expect(page.locator("input[name=trial_index]")).to_have_value("1")
    assert "第 1 题，共 91 题" in page.locator("#counter").inner_text()
    ctx.close()
