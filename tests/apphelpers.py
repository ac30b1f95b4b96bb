"""Taking a session through Flask's test client (the HTTP bots cover the real server), and
a small protocol for the end-to-end tests."""

from __future__ import annotations

import re
from pathlib import Path

import yaml

from study_app.bots import Page

ROOT = Path(__file__).resolve().parents[1]


def page(resp) -> Page:
    assert resp.status_code == 200, (resp.status_code, resp.get_data(as_text=True)[:300])
    return Page(resp.get_data(as_text=True))


def consent(client) -> Page:
    """Welcome → info → consent (agree); returns the first trial page (the practice)."""
    welcome = page(client.get("/"))
    info = page(client.get(welcome.links["start"]))
    form = page(client.get(info.links["next"]))
    instr = page(client.post("/consent", data={"csrf_token": form.hidden["csrf_token"],
                                               "decision": "agree"}, follow_redirects=True))
    return page(client.get(instr.links["begin"]))


def answer(trial: dict, expression: str = "anger", intensity: int = 5, appeal: int = 4,
           **extra) -> dict:
    return {"trial_index": trial["index"], "response_expression": expression,
            "intensity": intensity, "appeal": appeal, "rt_ms": 1234.5, **extra}


def submit(client, token: str, trial: dict, **kw):
    return client.post("/trial", data={"csrf_token": token, **answer(trial, **kw)},
                       headers={"Accept": "application/json"})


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
        text = re.sub(r"\bmedia\b", condition, text)   # the factor, its uses and its texts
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
