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
    protocol = _protocol(tmp_path, {"min_rt_ms": 400, "max_rt_ms": 60000,
                                    "max_share_out_of_time": 0.2})
    raw = simulate_raw(protocol, n_participants=12, seed=3)
    fast = raw["participant_id"].unique()[:2]
    clicker = raw["participant_id"].isin(fast) & (raw["trial_index"] % 3 == 0)
    raw.loc[clicker, "rt_ms"] = 120.0              # a third of their trials: clicking through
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
