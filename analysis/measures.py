"""From raw trials to the dependent measures of a protocol's analysis plan."""

from __future__ import annotations

from collections.abc import Sequence

import pandas as pd

from emostudy.protocol import Protocol

__all__ = ["trial_scores", "cell_means"]


def trial_scores(raw: pd.DataFrame, protocol: Protocol) -> pd.DataFrame:
    """Measured (non-practice) trials with one column per measure of the plan.

    A ``match`` measure is 1 where the response equals the target (recognition:
    response_expression == emotion) and 0 otherwise; a ``rating`` measure is the rating.
    """
    trials = raw.loc[~raw["practice"].astype(bool)].copy()
    for name, m in protocol.analysis.measures.items():
        if m.kind == "match":
            trials[name] = (trials[m.column] == trials[m.target]).astype(float)
        else:
            trials[name] = trials[m.column].astype(float)
    return trials


def cell_means(
    scores: pd.DataFrame, measure: str, factors: Sequence[str],
    roles: Sequence[str] = ("primary", "secondary"), subject: str = "participant_id",
    between: Sequence[str] = ("media",),
) -> pd.DataFrame:
    """Each participant's mean of ``measure`` per cell of ``factors`` (over repetitions).

    Returns long data: subject, the between columns, the factors and ``value``.
    """
    part = scores.loc[scores["role"].isin(roles)]
    keys = [subject, *between, *factors]
    out = part.groupby(keys, sort=False, observed=True)[measure].mean().reset_index()
    return out.rename(columns={measure: "value"})
