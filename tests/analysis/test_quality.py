"""The protocol's quality rule: participants who answer out of time are excluded from every
analysis, and the report says who and why."""

from __future__ import annotations

import json

import pytest
import yaml
from conftest import PROTOCOL

from analysis.plan import exclusions, run_plan
from analysis.report import write_report
from analysis.simulate import simulate_raw
from emostudy.protocol import ProtocolError, load_protocol


def _protocol(tmp_path, quality: dict):
    spec = yaml.safe_load(PROTOCOL.read_text())
    spec["quality"] = quality
    path = tmp_path / "q.yaml"
    path.write_text(yaml.safe_dump(spec, allow_unicode=True, sort_keys=False))
    return load_protocol(path)


def test_fast_answerers_are_excluded_and_named(tmp_path):
    protocol = _protocol(
        tmp_path, {"min_rt_ms": 400, "max_rt_ms": 60000, "max_share_out_of_time": 0.2}
    )
    raw = simulate_raw(protocol, n_participants=12, seed=3)
    fast = raw["participant_id"].unique()[:2]
    clicker = raw["participant_id"].isin(fast) & (raw["trial_index"] % 3 == 0)
    raw.loc[clicker, "rt_ms"] = 120.0  # a third of their trials: clicking through
    res = run_plan(raw, protocol)
    assert list(res.exclusions["participant_id"]) == list(fast)
    assert "outside 400 ms – 60000 ms" in res.exclusions["reason"].iloc[0]
    assert not res.scores["participant_id"].isin(fast).any()
    assert {a.n_subjects for a in res.anovas if a.spec_id == "mixed"} == {10}
    index = write_report(res, tmp_path / "report", {"path": "raw.csv"})
    page = index.read_text()
    assert "<h2>Exclusions</h2>" in page and fast[0] in page
    data = json.loads((tmp_path / "report" / "anova.json").read_text())
    assert [e["participant_id"] for e in data["exclusions"]] == list(fast)


def test_no_rule_excludes_no_one_and_says_so(tmp_path):
    protocol = load_protocol(PROTOCOL)
    raw = simulate_raw(protocol, n_participants=6, seed=1)
    raw.loc[:, "rt_ms"] = 1.0
    assert exclusions(raw[~raw["practice"]], protocol).empty
    res = run_plan(raw, protocol)
    page = write_report(res, tmp_path / "r", {"path": "raw.csv"}).read_text()
    assert "sets no quality rule" in page


def test_bad_quality_rules_are_protocol_errors(tmp_path):
    with pytest.raises(ProtocolError, match="min_rt_ms must be below"):
        _protocol(tmp_path, {"min_rt_ms": 5000, "max_rt_ms": 100})
    with pytest.raises(ProtocolError, match="max_share_out_of_time"):
        _protocol(tmp_path, {"min_rt_ms": 100, "max_share_out_of_time": 2})


def test_catch_trial_failures_are_excluded_from_the_raw_csv_alone(tmp_path):
    """Catch rows (``catch_id``) are not measured; who failed more than the rule allows is
    excluded, with the reason, and one who also answered out of time gets both reasons."""
    import pandas as pd

    check = {
        "id": "catch_neutral",
        "character": "nova",
        "method": "baseline",
        "emotion": "anger",
        "instruction": {"en": "Choose Neutral."},
        "answer": {"response_expression": "neutral"},
    }
    protocol = _protocol(
        tmp_path,
        {
            "min_rt_ms": 400,
            "max_share_out_of_time": 0.2,
            "catch_trials": [check, {**check, "id": "catch_seven", "answer": {"intensity": 7}}],
            "max_catch_failures": 1,
        },
    )
    raw = simulate_raw(protocol, n_participants=12, seed=4)
    raw["catch_id"] = ""
    people = raw["participant_id"].unique()
    rows = []
    for k, pid in enumerate(people):
        first = raw[raw["participant_id"] == pid].iloc[5].copy()
        for j, cid in enumerate(("catch_neutral", "catch_seven")):
            row = first.copy()
            row["trial_index"] = 1000 + j
            row["catch_id"] = cid
            fails = k in (0, 1) or (k == 2 and j == 0)  # two fail both, one fails one
            row["response_expression"] = "anger" if fails else "neutral"
            row["intensity"] = 3 if fails else 7
            rows.append(row)
    raw = pd.concat([raw, pd.DataFrame(rows)], ignore_index=True)
    raw.loc[(raw["participant_id"] == people[1]) & (raw["trial_index"] % 2 == 0), "rt_ms"] = 90.0
    res = run_plan(raw, protocol)
    reasons = dict(zip(res.exclusions["participant_id"], res.exclusions["reason"], strict=True))
    assert sorted(reasons) == sorted(people[:2])  # one failure is allowed
    assert reasons[people[0]] == (
        "failed 2 of 2 catch trials (catch_neutral, catch_seven; 1 allowed)"
    )
    assert reasons[people[1]].startswith("49% of measured trials outside 400 ms – …")
    assert reasons[people[1]].endswith(
        "; failed 2 of 2 catch trials (catch_neutral, catch_seven; 1 allowed)"
    )
    assert not res.scores["catch_id"].ne("").any()  # catch rows are not measured
    page = write_report(res, tmp_path / "report", {"path": "raw.csv"}).read_text()
    assert "more than 1 of the 2 catch trials (catch_neutral, catch_seven)" in page
