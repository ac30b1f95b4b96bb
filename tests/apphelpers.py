"""Taking a session through Flask's test client (the HTTP bots cover the real server)."""

from __future__ import annotations

from study_app.bots import Page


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
