"""From raw trials to the dependent measures of a protocol's analysis plan."""

from __future__ import annotations

from collections.abc import Sequence

import pandas as pd

from emostudy.protocol import Protocol
from emostudy.vocabulary import HUMAN

__all__ = ["trial_scores", "catch_results", "cell_means"]


def trial_scores(raw: pd.DataFrame, protocol: Protocol) -> pd.DataFrame:
    """Measured trials (not the practice, not catch trials) with one column per measure of
    the plan.

    A ``match`` measure is 1 where the response equals the target (recognition:
    response_expression == emotion) and 0 otherwise; a ``rating`` measure is the rating.
    """
    keep = ~raw["practice"].astype(bool)
    if "catch_id" in raw.columns:
        keep &= raw["catch_id"].fillna("").astype(str).eq("")
    trials = raw.loc[keep].copy()
    for name, m in protocol.analysis.measures.items():
        if m.kind == "match":
            trials[name] = (trials[m.column] == trials[m.target]).astype(float)
        else:
            trials[name] = trials[m.column].astype(float)
    return trials


def catch_results(raw: pd.DataFrame, protocol: Protocol) -> pd.DataFrame:
    """One row per answered catch trial: participant_id, catch_id and whether the answer
    followed the instruction (``passed``)."""
    columns = ["participant_id", "catch_id", "passed"]
    if "catch_id" not in raw.columns:
        return pd.DataFrame(columns=columns)
    rows = raw.loc[raw["catch_id"].fillna("").astype(str).ne("")]
    passed = [protocol.quality.catch(r["catch_id"]).passed(r) for r in rows.to_dict("records")]
    return pd.DataFrame(
        {
            "participant_id": rows["participant_id"].to_numpy(),
            "catch_id": rows["catch_id"].to_numpy(),
            "passed": passed,
        },
        columns=columns,
    )


def cell_means(
    scores: pd.DataFrame,
    measure: str,
    factors: Sequence[str],
    roles: Sequence[str] = ("primary", "secondary"),
    subject: str = "participant_id",
    between: Sequence[str] = ("media",),
) -> pd.DataFrame:
    """Each participant's mean of ``measure`` per cell of ``factors`` (over repetitions).

    Returns long data: subject, the between columns, the factors and ``value``.
    """
    part = scores.loc[scores["role"].isin(roles)]
    keys = [subject, *between, *factors]
    out = part.groupby(keys, sort=False, observed=True)[measure].mean().reset_index()
    return out.rename(columns={measure: "value"})


def wide_table(
    raw: pd.DataFrame,
    protocol: Protocol,
    factors: Sequence[str] = ("method", "character", "emotion"),
) -> pd.DataFrame:
    """One row per participant, one column per measure and cell, as SPSS and JASP expect.

    Columns are ``{measure}_{method}_{character}_{emotion}`` (human trials appear as
    ``..._human_human_...``); participants missing a cell get an empty value.

    >>> from emostudy.protocol import load_protocol
    >>> from analysis.simulate import simulate_raw
    >>> p = load_protocol("protocols/mm23.yaml")
    >>> wide = wide_table(simulate_raw(p, 2, seed=1), p)
    >>> wide.shape, list(wide.columns[:3])
    ((2, 275), ['participant_id', 'media', 'recognition_human_human_neutral'])
    """
    scores = trial_scores(raw, protocol)
    between = list(protocol.between_factors)
    out = scores[["participant_id", *between]].drop_duplicates("participant_id")
    out = out.set_index("participant_id")
    rank = {f: {v: i for i, v in enumerate((HUMAN, *protocol.levels(f)))} for f in factors}
    for name in protocol.analysis.measures:
        means = scores.groupby(["participant_id", *factors], sort=False)[name].mean()
        wide = means.unstack(list(factors))
        wide = wide[
            sorted(
                wide.columns,
                key=lambda c: tuple(
                    rank[f].get(v, len(rank[f])) for f, v in zip(factors, c, strict=True)
                ),
            )
        ]
        wide.columns = ["_".join([name, *map(str, c)]) for c in wide.columns]
        out = out.join(wide)
    return out.reset_index()
