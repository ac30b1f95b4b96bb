"""Bad long-format input: a clear error naming rows/subjects, never a silent result."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from analysis import DesignError, build_design, rm_anova


def good() -> pd.DataFrame:
    rng = np.random.default_rng(0)
    return pd.DataFrame(
        {
            "s": np.repeat(np.arange(6), 3),
            "t": ["a", "b", "c"] * 6,
            "g": np.repeat(["x", "y"] * 3, 3),
            "y": rng.normal(size=18),
        }
    )


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda d: d.drop(columns="y"), r"missing column\(s\) \['y'\]"),
        (
            lambda d: d.assign(y=d.y.where(d.index != 4)),
            r"'y' has missing or non-numeric values in row\(s\) 6",
        ),
        (lambda d: d.assign(y=d.y.astype(object).where(d.index != 2, "abc")), r"row\(s\) 4"),
        (
            lambda d: pd.concat([d, d.iloc[[0]]]),
            r"share a subject and within cell .* row\(s\) 2, 20",
        ),
        (lambda d: d.drop(index=[5]), r"1 subject\(s\) lack values in some within cells: \[1\]"),
        (
            lambda d: d.assign(g=d.g.where(d.index != 0, "y")),
            r"between factor 'g' changes within subject\(s\) \[0\]",
        ),
        (lambda d: d.assign(t="a"), r"within factor 't' needs at least 2 levels"),
        (lambda d: d.assign(s=d.s.where(d.index != 3)), r"column 's' is empty in row\(s\) 5"),
    ],
)
def test_bad_input_names_the_problem(mutate, message):
    with pytest.raises(DesignError, match=message):
        rm_anova(mutate(good()), "y", "s", "t", "g")


def test_drop_incomplete_says_who():
    d = good().drop(index=[5])
    design = build_design(d, "y", "s", "t", "g", drop_incomplete=True)
    assert design.dropped == (1,) and design.n_subjects == 5
    assert rm_anova(d, "y", "s", "t", "g", drop_incomplete=True).loc[0, "df2"] == 3


def test_bad_options():
    with pytest.raises(ValueError, match="correction must be one of"):
        rm_anova(good(), "y", "s", "t", correction="greenhouse")
    with pytest.raises(ValueError, match="ss_type must be 2 or 3"):
        rm_anova(good(), "y", "s", "t", ss_type=1)
    with pytest.raises(DesignError, match="both within and between"):
        rm_anova(good(), "y", "s", "t", "t")
