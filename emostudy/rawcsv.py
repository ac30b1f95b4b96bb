"""The raw trial CSV contract: one row per answered trial (see docs/contracts.md).

Written by study_app (and ``emostudy simulate``), read by analysis. :func:`read_raw_csv`
checks every row and raises :class:`RawCsvError` naming the file, row and field.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd

from emostudy.atomic import atomic_write_text
from emostudy.errors import InputError
from emostudy.protocol import Protocol
from emostudy.userfiles import check_regular_file
from emostudy.vocabulary import EMOTIONS, HUMAN, METHODS, RESPONSES, ROLES

__all__ = [
    "RAW_COLUMNS",
    "CODEBOOK",
    "RawCsvError",
    "read_raw_csv",
    "check_csv_budget",
    "validate_raw",
    "write_raw_csv",
    "raw_csv_text",
    "condition_column",
    "raw_columns",
    "csv_text",
    "csv_cell",
]

# column → (required, description). Order is the file's column order.
CODEBOOK: dict[str, tuple[bool, str]] = {
    "participant_id": (True, "random participant code (no personal data)"),
    "media": (
        True,
        "between-subject condition: the level of the protocol's stimulus-kind "
        "factor; the column takes that factor's name (`stimulus_kind_by`; "
        "mm23: media, video or image)",
    ),
    "trial_index": (True, "0 for the practice trial, then 1..n in the order presented"),
    "practice": (True, "true for the practice trial (excluded from analysis), else false"),
    "stimulus_id": (True, "manifest id: {character}-{method}-{emotion}-a{actor}-{kind}"),
    "character": (True, "character id, or 'human' for the actor's own recording"),
    "role": (True, "human | primary | secondary"),
    "method": (True, "human | baseline | interpolation | blendshape"),
    "emotion": (True, "intended emotion: " + " | ".join(EMOTIONS)),
    "response_expression": (True, "perceived expression: " + " | ".join(RESPONSES)),
    "intensity": (True, "rating 1 (Not at all) .. 7 (Extremely)"),
    "appeal": (True, "attractiveness rating 1 (Not at all) .. 7 (Extremely)"),
    "rt_ms": (True, "ms from stimulus onset (image painted / video playing) to submit"),
    "presented_at": (True, "ISO 8601 UTC time the trial was served"),
    "answered_at": (True, "ISO 8601 UTC time the answer was stored"),
    "protocol_id": (True, "protocol id (mm23)"),
    "protocol_version": (True, "protocol version string"),
    # Optional columns written by study_app / simulate.
    "actor": (False, "two-digit actor id of the performance behind the stimulus"),
    "kind": (False, "image | video"),
    "video_started_ms": (False, "ms from serving the trial to the video's first frame"),
    "playback_events": (
        False,
        "video play/stall/error events (an image's error too), ';'-separated",
    ),
    "playback_error": (False, "true when the video failed to play or the image to load"),
    "language": (False, "interface language of the session (en | zh)"),
    "catch_id": (
        False,
        "the protocol's catch trial (attention check, quality.catch_trials) "
        "this row answered, else empty; catch rows are not analysed, they "
        "decide the catch-trial exclusions",
    ),
}
RAW_COLUMNS = [c for c, (req, _) in CODEBOOK.items() if req]
_CONDITION = "media"  # the codebook's name for the condition column (mm23's factor)


def condition_column(protocol: Protocol | None) -> str:
    """The name of the between-subject condition column: the protocol's stimulus-kind
    factor (``media`` when no protocol is given)."""
    return protocol.stimulus_kind_by if protocol is not None else _CONDITION


def raw_columns(protocol: Protocol | None = None, required: bool = True) -> list[str]:
    """The contract's columns in file order, the condition column named for ``protocol``
    (only the required ones unless ``required=False``)."""
    cond = condition_column(protocol)
    return [
        cond if c == _CONDITION else c for c, (req, _) in CODEBOOK.items() if req or not required
    ]


_TRUE = {"true", "1", "yes"}
_FALSE = {"false", "0", "no"}
_MAX_ERRORS = 20


class RawCsvError(InputError):
    """A raw trial CSV that does not follow the contract."""


def _row(i: int) -> int:
    return i + 2  # header is line 1


def validate_raw(
    df: pd.DataFrame, protocol: Protocol | None = None, source: str = "raw.csv"
) -> pd.DataFrame:
    """Check a raw trial table (strings as read) and return it with typed columns."""
    columns, cond = raw_columns(protocol), condition_column(protocol)
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise RawCsvError(
            f"{source}: missing column(s) {missing}; a raw trial CSV has "
            f"{columns} (see docs/contracts.md)"
        )
    df = df.reset_index(drop=True).copy()
    errors: list[str] = []

    def bad(mask: np.ndarray, field: str, why) -> None:
        for i in np.flatnonzero(mask)[: _MAX_ERRORS - len(errors)]:
            errors.append(f"{source}:row {_row(i)}: field '{field}': {why(df.at[i, field])}")

    for col in columns:
        s = df[col].astype(str).str.strip()
        df[col] = s
        bad((s == "") | (s.str.lower() == "nan"), col, lambda v: "is empty")

    choices = {
        "role": ROLES,
        "method": METHODS,
        "emotion": EMOTIONS,
        "response_expression": RESPONSES,
    }
    if protocol is not None:
        choices[cond] = protocol.levels(protocol.stimulus_kind_by)
        choices["character"] = (*protocol.levels("character"), HUMAN)
    for col, allowed in choices.items():
        s = df[col]
        bad(
            (s != "") & ~s.isin(allowed), col, lambda v, a=allowed: f"{v!r} is not one of {list(a)}"
        )

    prac = df["practice"].str.lower()
    bad((prac != "") & ~prac.isin(_TRUE | _FALSE), "practice", lambda v: f"{v!r} is not true/false")
    df["practice"] = prac.isin(_TRUE)

    ti = pd.to_numeric(df["trial_index"], errors="coerce")
    bad(
        df["trial_index"].ne("") & (ti.isna() | (ti < 0) | (ti % 1 != 0)),
        "trial_index",
        lambda v: f"{v!r} is not a whole number ≥ 0",
    )

    for col in ("intensity", "appeal"):
        lo, hi = 1, 7
        if protocol is not None:
            lo, hi = protocol.question(col).scale
        x = pd.to_numeric(df[col], errors="coerce")
        bad(
            df[col].ne("") & (x.isna() | (x % 1 != 0) | (x < lo) | (x > hi)),
            col,
            lambda v, lo=lo, hi=hi: f"{v!r} is not a whole number in {lo}..{hi}",
        )
        df[col] = x
    rt = pd.to_numeric(df["rt_ms"], errors="coerce")
    bad(df["rt_ms"].ne("") & (rt.isna() | (rt < 0)), "rt_ms", lambda v: f"{v!r} is not a time ≥ 0")
    df["rt_ms"] = rt
    for col in ("presented_at", "answered_at"):
        t = pd.to_datetime(df[col], errors="coerce", utc=True, format="ISO8601")
        bad(df[col].ne("") & t.isna(), col, lambda v: f"{v!r} is not an ISO 8601 time")

    if "catch_id" in df.columns:
        df["catch_id"] = df["catch_id"].astype(str).str.strip().replace("nan", "")
        if protocol is not None:
            known = [c.id for c in protocol.quality.catch_trials]
            bad(
                df["catch_id"].ne("") & ~df["catch_id"].isin(known),
                "catch_id",
                lambda v: f"{v!r} is not one of the protocol's catch trials {known}",
            )
    if protocol is not None:
        bad(
            df["protocol_id"].ne(protocol.id) & df["protocol_id"].ne(""),
            "protocol_id",
            lambda v: f"{v!r} is not this protocol ({protocol.id!r})",
        )
        bad(
            df["protocol_version"].ne(protocol.version) & df["protocol_version"].ne(""),
            "protocol_version",
            lambda v: f"{v!r} differs from the protocol's {protocol.version!r}",
        )
    if errors:
        raise RawCsvError(f"{source}: {len(errors)}+ problem(s)\n  " + "\n  ".join(errors))

    df["trial_index"] = ti.astype(int)
    dup = df.duplicated(["participant_id", "trial_index"], keep=False)
    if dup.any():
        rows = [str(_row(i)) for i in np.flatnonzero(dup)[:10]]
        raise RawCsvError(
            f"{source}: rows {', '.join(rows)}: the same participant_id and "
            "trial_index appear more than once (duplicate rows)"
        )
    conditions = df.groupby("participant_id")[cond].nunique()
    if (conditions > 1).any():
        raise RawCsvError(
            f"{source}: participant(s) "
            f"{list(conditions.index[conditions > 1][:10])} have rows in more "
            f"than one {cond} condition"
        )
    return df


# What a raw CSV may take before it is parsed (issue 47: a million columns ran for minutes,
# one 2 GB line took 6 GB): a study of 5,000 participants × 200 trials is about 300 MB.
MAX_CSV_BYTES = 1024 * 1024 * 1024
MAX_LINE_BYTES = 64 * 1024
MAX_COLUMNS = 256


def check_csv_budget(path: Path) -> None:
    """A regular file within :data:`MAX_CSV_BYTES`, no line over :data:`MAX_LINE_BYTES` and a
    header of at most :data:`MAX_COLUMNS` columns, checked in one streaming pass."""
    check_regular_file(path, str(path), MAX_CSV_BYTES, RawCsvError)
    with open(path, "rb") as f:
        for n, line in enumerate(iter(lambda: f.readline(MAX_LINE_BYTES + 1), b""), 1):
            if len(line) > MAX_LINE_BYTES:
                raise RawCsvError(f"{path}:row {n}: longer than {MAX_LINE_BYTES // 1024} KB")
            if n == 1 and line.count(b",") >= MAX_COLUMNS:
                raise RawCsvError(
                    f"{path}: the header has {line.count(b',') + 1} columns, more than "
                    f"{MAX_COLUMNS}"
                )


def read_raw_csv(path: str | Path, protocol: Protocol | None = None) -> pd.DataFrame:
    """Read and validate a raw trial CSV (against ``protocol`` when given)."""
    path = Path(path)
    check_csv_budget(path)
    try:
        df = pd.read_csv(path, dtype=str, keep_default_na=False, encoding="utf-8")
    except FileNotFoundError:
        raise RawCsvError(f"{path}: no such file") from None
    except (pd.errors.ParserError, UnicodeDecodeError, pd.errors.EmptyDataError) as exc:
        raise RawCsvError(f"{path}: not a readable CSV: {exc}") from None
    if df.empty:
        raise RawCsvError(f"{path}: no data rows")
    return validate_raw(df, protocol, source=str(path))


def _bool_text(v) -> str:
    if isinstance(v, str):
        return v
    return "" if pd.isna(v) else "true" if v else "false"


_FORMULA_START = ("=", "+", "-", "@", "\t", "\r")
_NUMBER = re.compile(r"[-+]?[0-9]+(\.[0-9]*)?([eE][-+]?[0-9]+)?")


def csv_cell(value):
    """A cell that a spreadsheet will not run: text starting with ``= + - @``, a tab or a
    carriage return gets a leading ``'`` (OWASP's CSV-injection rule); numbers are left. A
    carriage return inside text becomes a newline, which the writer quotes (it would leave a
    bare CR unquoted, and readers split the row there)."""
    if not isinstance(value, str):
        return value
    if value.startswith(_FORMULA_START) and not _NUMBER.fullmatch(value):
        value = "'" + value
    return value.replace("\r\n", "\n").replace("\r", "\n")


def csv_text(df: pd.DataFrame) -> str:
    """``df`` as CSV text with every text cell made safe for spreadsheets (:func:`csv_cell`):
    what every CSV export of the project writes."""
    out = df.copy()
    for col in out.columns:
        if out[col].dtype == object or pd.api.types.is_string_dtype(out[col]):
            out[col] = out[col].map(csv_cell)
    return out.to_csv(index=False, lineterminator="\n")


def raw_csv_text(df: pd.DataFrame, protocol: Protocol | None = None) -> str:
    """The CSV text: contract columns first, in order, then any extra ones (the condition
    column named for ``protocol``)."""
    columns = raw_columns(protocol)
    extra = [c for c in df.columns if c not in columns]
    out = df[columns + extra].copy()
    for col in ("practice", "playback_error"):
        if col in out:
            out[col] = out[col].map(_bool_text)
    return csv_text(out)


def write_raw_csv(df: pd.DataFrame, path: str | Path, protocol: Protocol | None = None) -> Path:
    """Write the contract columns first (then any extra ones), atomically."""
    return atomic_write_text(path, raw_csv_text(df, protocol))
