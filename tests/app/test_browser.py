"""End to end in Debian's Chromium (headless, driven by Playwright): full sessions by keyboard,
a reload that resumes, and a corrupt video that is recorded and does not block."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest
import sqlalchemy as sa
from conftest import CORRUPT_VIDEO

from study_app import db
from study_app.server import ServerProcess

pytestmark = pytest.mark.browser
ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = "/usr/bin/chromium"
FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run"]


@pytest.fixture
def browser_context(tmp_path):
    if not os.path.exists(CHROMIUM):
        msg = f"{CHROMIUM} is missing (make sysdeps installs Debian's chromium)"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        def new_context():
            profile = tmp_path / f"profile-{len(list(tmp_path.glob('profile-*')))}"
            return pw.chromium.launch_persistent_context(
                str(profile), executable_path=CHROMIUM, headless=True, args=FLAGS,
                viewport={"width": 1280, "height": 900})
        yield new_context


@pytest.fixture
def server(tmp_path, cards):
    instance = tmp_path / "instance"
    with ServerProcess(["--protocol", str(ROOT / "protocols" / "mm23.yaml"), "--stimuli",
                        str(cards)], instance=instance, log=tmp_path / "server.log") as srv:
        srv.instance = instance
        yield srv


def _index(page) -> int:
    return int(page.locator("input[name=trial_index]").input_value())


def _wait_until_playing_or_failed(page, timeout_s: float = 15.0) -> None:
    """A participant answers after the clip has started (or after its error showed); on a
    busy machine the keyboard is faster than the first decoded frame."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if page.input_value("input[name=video_started_ms]") or \
                page.locator("#video-error").is_visible():
            return
        page.wait_for_timeout(50)
    raise AssertionError(f"trial {_index(page)}: the clip neither played nor failed")


def _answer_by_keyboard(page, keys: str = "351") -> None:
    from playwright.sync_api import expect

    before = _index(page)
    if page.locator("video#media").count():
        _wait_until_playing_or_failed(page)
    for k in keys:
        page.keyboard.press(k)
    page.keyboard.press("Enter")
    # (Playwright's locator waits, not wait_for_function: the app's CSP forbids eval.)
    if before == 91:
        page.wait_for_url("**/done", timeout=15000)
    else:
        expect(page.locator("input[name=trial_index]")).to_have_value(str(before + 1),
                                                                      timeout=15000)


def _session(context, url: str, reload_at: int, shot: Path | None = None) -> str:
    page = context.new_page()
    errors: list[str] = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.goto(url + "/")
    page.keyboard.press("Enter")                   # Start (focused)
    page.wait_for_url("**/info")
    page.keyboard.press("Enter")                   # Next
    page.wait_for_url("**/consent")
    page.keyboard.press("Enter")                   # I agree (focused)
    page.wait_for_url("**/instructions")
    page.keyboard.press("Enter")                   # Begin the practice trial
    page.wait_for_url("**/trial")
    kind = "video" if page.locator("video#media").count() else "image"
    while page.url.endswith("/trial"):
        if _index(page) == reload_at:
            if shot is not None:
                page.screenshot(path=str(shot))
            page.reload()
            page.wait_for_selector("#answer")
            assert _index(page) == reload_at        # resumes at the first unanswered trial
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
        kinds.append(_session(ctx, server.url, reload_at=40 + i,
                              shot=tmp_path / f"trial-{i}.png"))
        ctx.close()
    assert sorted(kinds) == ["image", "video"]           # balanced: one each
    engine = db.make_engine(db.default_url(server.instance))
    with engine.connect() as conn:
        rows = conn.execute(sa.select(db.responses, db.participants.c.condition)
                            .join(db.participants)).mappings().all()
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


def test_mouse_answers_and_chinese_on_a_tablet(server, browser_context):
    ctx = browser_context()
    page = ctx.new_page()
    page.set_viewport_size({"width": 768, "height": 1024})   # an iPad in portrait
    page.goto(server.url + "/?lang=zh")
    assert "欢迎" in page.content()
    page.click("#start")
    page.click("#next")
    page.click("#agree")
    page.click("#begin")
    assert "角色表现的是哪种表情" in page.content()
    # Everything to answer fits the tablet's width (no sideways scrolling).
    for sel in ("#submit", "#q-response_expression label >> nth=-1", "#q-appeal label >> nth=-1",
                "#media"):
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
