"""Raw CSVs are hostile input too (issue 47): one of practice rows only, a huge line or a
million columns gets a one-line error and exit 2 before anything large is allocated; a
participant id that a spreadsheet would run is neutralised in every table of the report;
and a fuzzer mutates a real raw CSV's cells."""

from __future__ import annotations

import csv
import io

import pytest
from conftest import FUZZ
from hypothesis import given
from hypothesis import strategies as st

from analysis.simulate import simulate_raw
from emostudy.cli import main
from emostudy.errors import InputError
from emostudy.rawcsv import raw_csv_text, read_raw_csv

PROTOCOL = "protocols/mm23.yaml"


@pytest.fixture(scope="module")
def raw(mm23):
    return simulate_raw(mm23, 4, seed=5)


def _analyze(tmp_path, text: str, capsys) -> tuple[int, str]:
    path = tmp_path / "raw.csv"
    path.write_text(text)
    code = main(["analyze", str(path), "--protocol", PROTOCOL, "--out", str(tmp_path / "rep")])
    return code, capsys.readouterr().err


def test_practice_rows_only_is_a_named_error(raw, mm23, tmp_path, capsys):
    code, err = _analyze(tmp_path, raw_csv_text(raw[raw["practice"]], mm23), capsys)
    assert code == 2 and "no measured trials to analyse" in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "rep").exists()


@pytest.mark.parametrize(
    "text, message",
    [
        ("participant_id\n" + "x" * 200_000 + "\n", "row 2: longer than 64 KB"),
        (
            ",".join(f"c{i}" for i in range(2000)) + "\n" + "1," * 1999 + "1\n",
            "columns, more than 256",
        ),
        (",".join(f"c{i}" for i in range(10**6)) + "\n", "row 1: longer than 64 KB"),
    ],
)
def test_oversized_csvs_are_refused_before_parsing(tmp_path, capsys, text, message):
    code, err = _analyze(tmp_path, text, capsys)
    assert code == 2 and message in err, err


def test_a_fifo_is_not_read(tmp_path, capsys):
    import os

    os.mkfifo(tmp_path / "raw.csv")  # reading it would wait for ever
    code = main(
        [
            "analyze",
            str(tmp_path / "raw.csv"),
            "--protocol",
            PROTOCOL,
            "--out",
            str(tmp_path / "rep"),
        ]
    )
    assert code == 2 and "not a regular file" in capsys.readouterr().err


def test_report_tables_neutralise_formulas(mm23, tmp_path, capsys):
    """A participant id such as ``\\t=1+1`` (a raw CSV not written by us) reaches the outlier
    tables as text a spreadsheet shows, not as ``=1+1``, a formula it runs."""
    raw = simulate_raw(mm23, 12, seed=5)
    ids = sorted(raw["participant_id"].unique())
    # Everyone rates 4 but the first, who rates 1: an outlier of every cell of the ratings.
    raw.loc[raw["participant_id"] != ids[0], "intensity"] = 4
    raw.loc[raw["participant_id"] == ids[0], "intensity"] = 1
    text = (
        raw_csv_text(raw, mm23).replace(f"{ids[0]},", "\t=1+1,").replace(f"{ids[1]},", "@SUM(A1),")
    )
    code, _ = _analyze(tmp_path, text, capsys)
    assert code == 0
    cells = [
        cell
        for table in (tmp_path / "rep" / "tables").glob("*.csv")
        for row in csv.reader(io.StringIO(table.read_text()))
        for cell in row
    ]
    assert [c for c in cells if "=1+1" in c] and [c for c in cells if "SUM(A1)" in c]
    assert not [c for c in cells if c.lstrip(" \t").startswith(("=", "@"))]


@FUZZ
@given(data=st.data())
def test_mutated_raw_csvs_read_or_fail_with_a_named_error(raw, mm23, tmp_path, data):
    """Up to four cells replaced by anything (text, numbers, quotes, separators, newlines):
    the CSV validates, or it is an error naming the file; nothing else escapes."""
    rows = list(csv.reader(io.StringIO(raw_csv_text(raw.head(30), mm23))))
    for _ in range(data.draw(st.integers(1, 4))):
        r = data.draw(st.integers(0, len(rows) - 1))
        c = data.draw(st.integers(0, len(rows[r]) - 1))
        rows[r][c] = data.draw(st.text(alphabet=st.sampled_from('a1.-=,"\n\t é0'), max_size=12))
    out = io.StringIO()
    csv.writer(out).writerows(rows)
    path = tmp_path / "raw.csv"
    path.write_text(out.getvalue())
    try:
        read_raw_csv(path, mm23)
    except InputError as exc:
        assert str(path) in str(exc)
