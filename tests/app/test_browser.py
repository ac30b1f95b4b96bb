"""End to end in Debian's Chromium (headless, driven by Playwright): full sessions by keyboard,
a reload that resumes, and a corrupt video that is recorded and does not block."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
import sqlalchemy as sa
from conftest import CORRUPT_VIDEO

from study_app import db
from study_app.server import ServerProcess

pytestmark = pytest.mark.browser
ROOT = Path(__file__).resolve().parents[2]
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


def _to_first_trial(page, url: str) -> None:
    page.goto(url + "/")
    for step in ("info", "consent", "instructions", "trial"):
        page.keyboard.press("Enter")
        page.wait_for_url(f"**/{step}")


def _first_trial_with_script_held(server, browser_context, kind: str, fail_stimuli=False):
    """A page at trial 0 of a session in ``kind``'s condition whose trial.js is held (the
    second item is the held requests); with ``fail_stimuli`` every stimulus request fails
    as on a broken network."""
    for _ in range(2):                       # balanced conditions: one of two is ``kind``'s
        page = browser_context().new_page()
        held = []
        page.route("**/static/trial.js*", held.append)   # answered by the test, later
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
        page.wait_for_timeout(50)            # the other condition's script is let through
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
    _wait_until_playing_or_failed(page, timeout_s=10)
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
    assert box is not None and box["width"] > 0          # its place is kept
    held.pop().continue_()
    expect(page.locator("#media")).to_be_visible(timeout=10000)


def _responses(server) -> list:
    """The stored answers, in trial order."""
    engine = db.make_engine(db.default_url(server.instance))
    with engine.connect() as conn:
        return conn.execute(sa.select(db.responses).order_by(db.responses.c.trial_index)
                            ).mappings().all()


def test_images_that_fail_before_the_script_listens_are_recorded(server, browser_context):
    """On a broken network the first image fails before the page's script came, and the
    next one while it was preloaded: both are shown as failed, with the image's wording, and
    stored as playback errors."""
    from playwright.sync_api import expect

    page, held = _first_trial_with_script_held(server, browser_context, "image",
                                               fail_stimuli=True)
    _release_when(page, held, "m => m.complete")
    for index in (0, 1):
        expect(page.locator("#video-error")).to_be_visible(timeout=10000)
        assert "image could not be shown" in page.locator("#video-error").inner_text()
        _answer_by_keyboard(page)
        assert _index(page) == index + 1
    rows = _responses(server)
    assert [(r["trial_index"], r["playback_error"]) for r in rows] == [(0, True), (1, True)]
    assert all("error:load" in r["playback_events"] for r in rows)


# A browser that starts media only inside a tap's handler (iOS in Low Power Mode): play()
# anywhere else is rejected as Safari rejects it. A refused clip reads NETWORK_NO_SOURCE
# (3), as one does while its source is still being chosen (CI met that once).
_NEEDS_A_TAP = """
(function () {
  var proto = HTMLMediaElement.prototype, play = proto.play, inTap = false;
  var state = Object.getOwnPropertyDescriptor(proto, "networkState");
  document.addEventListener("click", function () {
    inTap = true; setTimeout(function () { inTap = false; }, 0);
  }, true);
  Object.defineProperty(proto, "networkState", { configurable: true, get: function () {
    return this.refused ? 3 : state.get.call(this);
  } });
  proto.play = function () {
    this.refused = !inTap;
    if (this.refused) {
      return Promise.reject(new DOMException("needs a gesture", "NotAllowedError"));
    }
    return play.call(this);
  };
}());
"""


def test_a_clip_the_browser_will_not_start_gets_a_play_button(server, browser_context):
    from playwright.sync_api import expect

    for _ in range(2):                       # balanced conditions: one of two is the video's
        page = browser_context().new_page()
        page.add_init_script(_NEEDS_A_TAP)
        _to_first_trial(page, server.url)
        if page.locator("video#media").count():
            break
    else:
        pytest.fail("no session was in the video condition")
    for index in (0, 1):                     # the first page's clip, then one the script shows
        expect(page.locator("#play")).to_be_visible(timeout=10000)
        assert page.input_value("input[name=video_started_ms]") == ""
        page.click("#play")
        _wait_until_playing_or_failed(page, timeout_s=10)
        expect(page.locator("#play")).to_be_hidden()
        _answer_by_keyboard(page)
        assert _index(page) == index + 1
    rows = _responses(server)
    assert [r["trial_index"] for r in rows] == [0, 1]
    for r in rows:
        events = r["playback_events"].split(";")
        # (a stall may come between, on a busy machine)
        names = [e.split("@")[0] for e in events if not e.startswith("stall")]
        assert names[:4] == ["play", "play-rejected", "tap", "playing"], events
        assert not r["playback_error"] and r["video_started_ms"] > 0


def _to_first_trial(page, url: str) -> None:
    page.goto(url + "/")
    for step in ("info", "consent", "instructions", "trial"):
        page.keyboard.press("Enter")
        page.wait_for_url(f"**/{step}")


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


# -- a participant recruited on Prolific -------------------------------------------------------

PROLIFIC_DONE = "https://app.prolific.com/submissions/complete?cc={code}"
PROLIFIC_OUT = "https://app.prolific.com/submissions/complete?cc=SCREENED"


@pytest.fixture
def prolific_server(tmp_path, cards):
    """The small protocol recruited on Prolific, with two catch trials that screen out and a
    device check (a window of at least 1024x600, and the practice clip plays)."""
    import yaml
    from apphelpers import write_small_protocol

    spec = yaml.safe_load(write_small_protocol(tmp_path).read_text())
    spec["recruitment"] = {"platform": "prolific", "completion_url": PROLIFIC_DONE,
                           "screenout_url": PROLIFIC_OUT}
    spec["quality"] = {
        "min_rt_ms": 100, "on_catch_failure": "screen_out", "max_catch_failures": 0,
        "device": {"min_width": 1024, "min_height": 600, "video": True},
        "catch_trials": [
            {"id": "catch_surprise", "character": "nova", "method": "interpolation",
             "emotion": "happiness", "answer": {"response_expression": "surprise",
                                                "intensity": 7},
             "instruction": {"en": "Whatever the face shows, choose Surprise and "
                                   "intensity 7.", "zh": "无论这张脸表现什么，请选择“惊讶”和强度 7。"}},
            {"id": "catch_neutral", "character": "tess", "method": "baseline",
             "emotion": "neutral", "answer": {"response_expression": "neutral"},
             "instruction": {"en": "Choose Neutral.", "zh": "请选择“中性”。"}}]}
    path = tmp_path / "prolific.yaml"
    path.write_text(yaml.safe_dump(spec, allow_unicode=True, sort_keys=False))
    instance = tmp_path / "instance"
    with ServerProcess(["--protocol", str(path), "--stimuli", str(cards)], instance=instance,
                       log=tmp_path / "server.log") as srv:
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
    page.keyboard.press("Enter")                   # Start
    page.wait_for_url("**/info")
    page.keyboard.press("Enter")                   # Next → the device check → consent
    page.wait_for_url("**/consent", timeout=20000)
    page.keyboard.press("Enter")                   # I agree
    page.wait_for_url("**/instructions")
    page.keyboard.press("Enter")
    page.wait_for_url("**/trial")
    instructions = []
    while not visited:
        before = _index(page)
        if page.locator("video#media").count():
            _wait_until_playing_or_failed(page)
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
        "Attention check: Whatever the face shows, choose Surprise and intensity 7."]
    engine = db.make_engine(db.default_url(prolific_server.instance))
    with engine.connect() as conn:
        (p,) = conn.execute(sa.select(db.participants)).mappings().all()
        catch = conn.execute(sa.select(db.responses.c.catch_id, db.responses.c.kind,
                                       db.responses.c.response_expression)
                             .where(db.responses.c.catch_id.is_not(None))).all()
    assert p["state"] == "completed" and p["platform_pid"] == pid
    assert visited == [PROLIFIC_DONE.replace("{code}", p["completion_code"])]
    assert p["n_trials"] == 1 + 14 + 2
    device = json.loads(p["device"])
    assert device["video"] == "played" and device["width"] >= 1024
    assert sorted(c.response_expression for c in catch) == ["neutral", "surprise"]


def _index_or_none(page) -> int | None:
    try:
        return _index(page)
    except Exception:        # navigated away (to the platform)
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
    page.add_init_script(_NEEDS_A_TAP)
    page.goto(f"{prolific_server.url}/?PROLIFIC_PID=eeeeffff00001111&STUDY_ID=s&SESSION_ID=u")
    page.click("#start")
    page.click("#next")
    expect(page.locator("#play")).to_be_visible(timeout=10000)
    page.click("#play")
    page.wait_for_url("**/consent", timeout=20000)
    page.click("#agree")                         # the participant's row starts here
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
