from __future__ import annotations

import pandas as pd
import pytest

from analysis.simulate import simulate_raw
from emostudy.rawcsv import RAW_COLUMNS, RawCsvError, read_raw_csv, write_raw_csv


@pytest.fixture(scope="module")
def raw_file(tmp_path_factory, mm23):
    path = tmp_path_factory.mktemp("raw") / "raw.csv"
    write_raw_csv(simulate_raw(mm23, 4, seed=1), path)
    return path


def edit(raw_file, tmp_path, fn) -> str:
    df = pd.read_csv(raw_file, dtype=str, keep_default_na=False)
    df = fn(df)
    out = tmp_path / "bad.csv"
    df.to_csv(out, index=False)
    return out


def test_roundtrip(raw_file, mm23):
    df = read_raw_csv(raw_file, mm23)
    assert list(df.columns[: len(RAW_COLUMNS)]) == RAW_COLUMNS
    assert len(df) == 4 * 92 and df["practice"].sum() == 4
    assert df["intensity"].between(1, 7).all()


def set_cell(row: int, col: str, value: str):
    def fn(df):
        df.loc[row, col] = value
        return df

    return fn


@pytest.mark.parametrize(
    "fn, message",
    [
        (lambda d: d.drop(columns="appeal"), r"missing column\(s\) \['appeal'\]"),
        (
            set_cell(3, "intensity", "9"),
            r"row 5: field 'intensity': '9' is not a whole number in 1\.\.7",
        ),
        (set_cell(0, "appeal", ""), r"row 2: field 'appeal': is empty"),
        (
            set_cell(7, "response_expression", "joy"),
            r"row 9: field 'response_expression': 'joy' is not one of",
        ),
        (set_cell(2, "method", "faceware"), r"row 4: field 'method'"),
        (set_cell(2, "media", "audio"), r"row 4: field 'media'"),
        (set_cell(5, "practice", "maybe"), r"row 7: field 'practice'"),
        (set_cell(5, "rt_ms", "-3"), r"row 7: field 'rt_ms'"),
        (set_cell(5, "presented_at", "yesterday"), r"row 7: field 'presented_at'"),
        (set_cell(1, "protocol_version", "0.9"), r"row 3: field 'protocol_version'"),
        (lambda d: pd.concat([d, d.iloc[[10]]]), r"the same participant_id and trial_index"),
    ],
)
def test_bad_rows_are_named(raw_file, tmp_path, mm23, fn, message):
    with pytest.raises(RawCsvError, match=message):
        read_raw_csv(edit(raw_file, tmp_path, fn), mm23)


def test_not_a_csv(tmp_path, mm23):
    with pytest.raises(RawCsvError, match="no such file"):
        read_raw_csv(tmp_path / "missing.csv", mm23)
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(RawCsvError, match="not a readable CSV"):
        read_raw_csv(tmp_path / "empty.csv", mm23)
