from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
REFS = SHARED / "stats-refs"
PROTOCOL = ROOT / "protocols" / "mm23.yaml"


def _need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"{path} is absent: these tests read the shared reference files from "
                    "../shared beside the project (CI has them)")
    return path


@pytest.fixture
def ref():
    """ref(case) -> (data, json) for a case of ../shared/stats-refs."""
    def load(case: str):
        _need(REFS)
        data = pd.read_csv(REFS / f"{case}.csv")
        return data, json.loads((REFS / f"{case}.json").read_text())
    return load


@pytest.fixture(scope="session")
def mm23():
    from emostudy.protocol import load_protocol
    return load_protocol(PROTOCOL)
