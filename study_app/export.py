"""From the database to the raw trial CSV contract (and the wide per-participant table)."""

from __future__ import annotations

import pandas as pd
import sqlalchemy as sa
from sqlalchemy.engine import Engine

from emostudy.rawcsv import CODEBOOK, condition_column, csv_text, raw_csv_text, validate_raw
from study_app import db

__all__ = ["raw_frame", "raw_csv", "wide_csv"]

EXPORT_COLUMNS = list(CODEBOOK)  # the condition column is renamed for the protocol


def raw_frame(engine: Engine, protocol=None) -> pd.DataFrame:
    """Every stored response of participants not withdrawn, as contract columns (text), the
    condition column named by the protocol's stimulus-kind factor.

    Practice rows are included and flagged (``practice = true``); analysis skips them.
    """
    p, r = db.participants.c, db.responses.c
    query = (
        sa.select(
            p.code.label("participant_id"),
            p.condition.label("media"),
            r.trial_index,
            r.practice,
            r.stimulus_id,
            r.character,
            r.role,
            r.method,
            r.emotion,
            r.response_expression,
            r.intensity,
            r.appeal,
            r.rt_ms,
            r.presented_at,
            r.answered_at,
            r.actor,
            r.kind,
            r.video_started_ms,
            r.playback_events,
            r.playback_error,
            p.language,
            r.catch_id,
            p.platform_ids,
        )
        .select_from(db.responses.join(db.participants))
        .where(p.state != db.State.WITHDRAWN)
        .order_by(p.id, r.trial_index)
    )
    with db.reading(engine) as conn:
        info = db.study_info(conn)
        rows = conn.execute(query).mappings().all()
    df = pd.DataFrame(
        rows,
        columns=[
            *(c for c in EXPORT_COLUMNS if c not in ("protocol_id", "protocol_version")),
            "platform_ids",
        ],
    )
    df["protocol_id"] = info["protocol_id"]
    df["protocol_version"] = info["protocol_version"]
    df["rt_ms"] = df["rt_ms"].map(lambda v: f"{v:g}")
    df["video_started_ms"] = df["video_started_ms"].map(lambda v: "" if pd.isna(v) else f"{v:g}")
    df["playback_events"] = df["playback_events"].fillna("")
    df["catch_id"] = df["catch_id"].fillna("")
    ids = _platform_columns(df.pop("platform_ids"), protocol)
    out = df[EXPORT_COLUMNS].rename(columns={"media": condition_column(protocol)})
    return pd.concat([out, ids], axis=1)


def _platform_columns(stored: pd.Series, protocol) -> pd.DataFrame:
    """The recruitment platform's ids as columns named as the platform names them
    (PROLIFIC_PID, …), after the contract's; none for a study without a platform. Without
    the protocol, the names the database stored (in order of first appearance), so that no
    id is dropped."""
    import json

    parsed: list[dict] = [json.loads(v) if isinstance(v, str) else {} for v in stored]
    if protocol is not None:
        names = protocol.recruitment.id_names
    else:
        names = tuple(dict.fromkeys(n for d in parsed for n in d))
    return pd.DataFrame({n: [d.get(n, "") for d in parsed] for n in names}, index=stored.index)


def raw_csv(engine: Engine, protocol=None) -> str:
    """The raw trial CSV text, checked against the contract before it leaves."""
    df = raw_frame(engine, protocol)
    if not df.empty:
        validate_raw(df.astype(str), protocol, source="export")
    return raw_csv_text(df, protocol)


def wide_csv(engine: Engine, protocol) -> str:
    """One row per participant, one column per measure × cell (for SPSS/JASP)."""
    from analysis.measures import wide_table  # analysis reads the raw table, never the db

    df = raw_frame(engine, protocol)
    if df.empty:
        return f"participant_id,{condition_column(protocol)}\n"
    raw = validate_raw(df.astype(str), protocol, source="export")
    wide = wide_table(raw, protocol)
    names = list(protocol.recruitment.id_names)
    if names:  # the platform ids beside the participant
        ids = df[["participant_id", *names]].drop_duplicates("participant_id")
        wide = ids.merge(wide, on="participant_id", how="right")
        wide = wide[["participant_id", *[c for c in wide.columns if c != "participant_id"]]]
    return csv_text(wide)
