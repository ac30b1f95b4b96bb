"""Taking a session through Flask's test client (the HTTP bots cover the real server), and
a small protocol for the end-to-end tests."""

from __future__ import annotations

import re
import time
from pathlib import Path

import yaml

from study_app.bot_http import Page

ROOT = Path(__file__).resolve().parents[1]


def page(resp) -> Page:
    assert resp.status_code == 200, (resp.status_code, resp.get_data(as_text=True)[:300])
    return Page(resp.get_data(as_text=True))


def consent(client) -> Page:
    """Welcome → info → consent (agree); returns the first trial page (the practice)."""
    welcome = page(client.get("/"))
    info = page(client.get(welcome.links["start"]))
    form = page(client.get(info.links["next"]))
    instr = page(
        client.post(
            "/consent",
            data={"csrf_token": form.hidden["csrf_token"], "decision": "agree"},
            follow_redirects=True,
        )
    )
    return page(client.get(instr.links["begin"]))


def answer(
    trial: dict, expression: str = "anger", intensity: int = 5, appeal: int = 4, **extra
) -> dict:
    return {
        "trial_index": trial["index"],
        "response_expression": expression,
        "intensity": intensity,
        "appeal": appeal,
        "rt_ms": 1234.5,
        **extra,
    }


def submit(client, token: str, trial: dict, **kw):
    return client.post(
        "/trial",
        data={"csrf_token": token, **answer(trial, **kw)},
        headers={"Accept": "application/json"},
    )


def complete(client, n: int | None = None) -> tuple[Page, list[dict]]:
    """Consent and answer ``n`` trials (all by default); returns the first page and acks."""
    first = consent(client)
    token, trial, acks = first.hidden["csrf_token"], first.trial, []
    while trial is not None and (n is None or len(acks) < n):
        resp = submit(client, token, trial)
        assert resp.status_code == 200, resp.get_json()
        acks.append(resp.get_json())
        trial = acks[-1]["next"]
    return first, acks


def write_small_protocol(folder: Path, condition: str = "media") -> Path:
    """mm23 cut to two characters and two emotions (the same schema, rules and plan); its
    between factor is called ``condition``."""
    text = (ROOT / "protocols" / "mm23.yaml").read_text()
    if condition != "media":
        text = re.sub(r"\bmedia\b", condition, text)  # the factor, its uses and its texts
    spec = yaml.safe_load(text)
    spec["id"] = "mm23_small"
    spec["factors"]["emotion"]["levels"] = ["neutral", "happiness"]
    spec["factors"]["character"]["levels"] = ["nova", "tess"]
    spec["characters"] = [c for c in spec["characters"] if c["id"] in ("nova", "tess")]
    spec["trial_sets"][2]["characters"] = ["tess"]
    spec["expected_trials"] = 2 + 6 + 6
    path = folder / "small.yaml"
    path.write_text(yaml.safe_dump(spec, allow_unicode=True, sort_keys=False))
    return path


# -- in the browser (Playwright pages) -----------------------------------------------------------
def trial_index(page) -> int:
    return int(page.locator("input[name=trial_index]").input_value())


def wait_until_playing_or_failed(page, timeout_s: float = 15.0) -> None:
    """A participant answers after the clip has started (or after its error showed); on a
    busy machine the keyboard is faster than the first decoded frame."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if (
            page.input_value("input[name=video_started_ms]")
            or page.locator("#video-error").is_visible()
        ):
            return
        page.wait_for_timeout(50)
    raise AssertionError(f"trial {trial_index(page)}: the clip neither played nor failed")


# A browser that starts media only inside a tap's handler (iOS in Low Power Mode): play()
# anywhere else is rejected as Safari rejects it. A refused clip reads NETWORK_NO_SOURCE
# (3), as one does while its source is still being chosen (CI met that once).
NEEDS_A_TAP = """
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


def self_signed_certificate(folder: Path) -> tuple[Path, Path]:
    """(key, certificate) for 127.0.0.1, made with openssl, valid for a day."""
    import subprocess

    key, cert = folder / "key.pem", folder / "cert.pem"
    subprocess.run(
        [
            "openssl",
            "req",
            "-x509",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-days",
            "1",
            "-subj",
            "/CN=127.0.0.1",
            "-addext",
            "subjectAltName=IP:127.0.0.1",
            "-keyout",
            str(key),
            "-out",
            str(cert),
        ],
        check=True,
        capture_output=True,
    )
    return key, cert
