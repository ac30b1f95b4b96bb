"""Confusion matrices: intended emotion × perceived expression, in percent."""

from __future__ import annotations

from collections.abc import Sequence

import pandas as pd

__all__ = ["confusion_matrix", "confusion_matrices"]


def confusion_matrix(
    data: pd.DataFrame,
    intended: str,
    perceived: str,
    labels: Sequence[str],
    response_labels: Sequence[str] | None = None,
) -> pd.DataFrame:
    """Row-normalised confusion matrix (percent of each intended row's responses).

    Rows are ``labels`` (intended emotions), columns ``response_labels`` (defaults to
    ``labels``; add "other" to count it). A row with no responses is all NaN.

    Examples
    --------
    >>> import pandas as pd
    >>> from analysis import confusion_matrix
    >>> df = pd.DataFrame({"emotion": ["anger", "anger", "fear", "fear"],
    ...                    "response": ["anger", "fear", "fear", "fear"]})
    >>> confusion_matrix(df, "emotion", "response", ["anger", "fear"])
    perceived  anger   fear
    intended
    anger       50.0   50.0
    fear         0.0  100.0
    """
    response_labels = list(response_labels) if response_labels is not None else list(labels)
    unknown = sorted(set(data[perceived].dropna().astype(str)) - set(response_labels))
    if unknown:
        raise ValueError(f"responses {unknown} are not among {response_labels}")
    counts = pd.crosstab(
        pd.Categorical(data[intended], categories=list(labels)),
        pd.Categorical(data[perceived], categories=response_labels),
        dropna=False,
    )
    pct = counts.div(counts.sum(axis=1).where(lambda s: s > 0), axis=0) * 100
    pct.index = pd.Index(list(labels), name="intended")
    pct.columns = pd.Index(response_labels, name="perceived")
    return pct.astype(float)


def confusion_matrices(
    data: pd.DataFrame,
    by: Sequence[str],
    intended: str,
    perceived: str,
    labels: Sequence[str],
    response_labels: Sequence[str] | None = None,
) -> dict[tuple, pd.DataFrame]:
    """One :func:`confusion_matrix` per combination of the ``by`` columns' levels."""
    out = {}
    for key, part in data.groupby(list(by), sort=False):
        out[key if isinstance(key, tuple) else (key,)] = confusion_matrix(
            part, intended, perceived, labels, response_labels
        )
    return out
