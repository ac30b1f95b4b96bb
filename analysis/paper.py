"""The paper's reported results (Pan et al., MM'23, section 5.5), to set ours beside them.

Means over all characters per method, for video and image, and the main effect of method
in each media condition's repeated-measures ANOVA, as printed in the paper.
"""

from __future__ import annotations

import pandas as pd

__all__ = ["PAPER_MEANS", "PAPER_METHOD_EFFECT", "paper_comparison"]

PAPER_MEANS = {
    "video": {
        "recognition": {"baseline": 0.116, "interpolation": 0.321, "blendshape": 0.348},
        "intensity": {"baseline": 4.286, "interpolation": 5.021, "blendshape": 5.048},
        "appeal": {"baseline": 4.158, "interpolation": 4.568, "blendshape": 4.524},
    },
    "image": {
        "recognition": {"baseline": 0.146, "interpolation": 0.515, "blendshape": 0.396},
        "intensity": {"baseline": 4.107, "interpolation": 4.765, "blendshape": 4.336},
        "appeal": {"baseline": 4.024, "interpolation": 4.741, "blendshape": 4.503},
    },
}
PAPER_METHOD_EFFECT = {
    ("video", "recognition"): "F(2, 22) = 26.531, p < .001",
    ("image", "recognition"): "F(2, 22) = 42.094, p < .001",
    ("video", "intensity"): "F(2, 22) = 62.811, p < .001",
    ("image", "intensity"): "F(2, 22) = 6.259, p = .007",
    ("video", "appeal"): "F(2, 22) = 6.259, p = .007",
    ("image", "appeal"): "F(1.209, 13.304) = 12.859, p = .002*",
}


def paper_comparison(
    descriptives: pd.DataFrame,
    method_tests: dict[tuple[str, str], str],
    media_factor: str = "media",
) -> pd.DataFrame:
    """One row per media × measure: the paper's and our means per method, and the method
    main effect (ours from ``method_tests[(media, measure)]``, APA text).

    ``descriptives`` has columns ``media_factor``, method, measure, mean (as the analysis
    plan writes them).
    """
    rows = []
    for media, measures in PAPER_MEANS.items():
        for measure, by_method in measures.items():
            row: dict[str, object] = {"media": media, "measure": measure}
            for method, paper_mean in by_method.items():
                ours = descriptives[
                    (descriptives[media_factor] == media)
                    & (descriptives["method"] == method)
                    & (descriptives["measure"] == measure)
                ]["mean"]
                row[f"paper {method}"] = paper_mean
                row[f"ours {method}"] = float(ours.iloc[0]) if len(ours) else float("nan")
            row["paper method effect"] = PAPER_METHOD_EFFECT[(media, measure)]
            row["our method effect"] = method_tests.get((media, measure), "—")
            rows.append(row)
    return pd.DataFrame(rows)
