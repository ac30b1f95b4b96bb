"""Debian's Chromium, headless, as the tests and benchmarks drive it through Playwright
(never a browser that Playwright downloads): a fresh profile folder each time, and the
flags that keep it from reaching the network or a GPU."""

from __future__ import annotations

from pathlib import Path

__all__ = ["CHROMIUM", "BROWSER_FLAGS", "FAKE_CAMERA_FLAGS", "launch_chromium"]

CHROMIUM = "/usr/bin/chromium"
BROWSER_FLAGS = (
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
)
# getUserMedia answered by a fake camera that plays a Y4M file in a loop, without asking.
FAKE_CAMERA_FLAGS = ("--use-fake-device-for-media-stream", "--use-fake-ui-for-media-stream")


def launch_chromium(pw, profile: Path, extra_args: tuple[str, ...] = (), **kw):
    """A persistent headless context of Debian's Chromium in ``profile`` (Playwright's
    ``sync_playwright()`` as ``pw``)."""
    return pw.chromium.launch_persistent_context(
        str(profile),
        executable_path=CHROMIUM,
        headless=True,
        args=[*BROWSER_FLAGS, *extra_args],
        **kw,
    )
