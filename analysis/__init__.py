"""Statistics for repeated-measures perceptual studies, from long-format data.

One function per statistic, tidy DataFrames out (pingouin's manner), numbers checked against
JASP, car, afex, ez, rstatix and statsmodels (tests/test_stats_refs.py).
"""

from analysis._design import Design, DesignError, build_design
from analysis.anova import anova_from_design, rm_anova
from analysis.assumptions import outliers_by_cell, shapiro_by_cell
from analysis.confusion import confusion_matrices, confusion_matrix
from analysis.posthoc import adjust_pvalues, pairwise_from_design, pairwise_tests

__all__ = [
    "Design", "DesignError", "adjust_pvalues", "anova_from_design", "build_design",
    "confusion_matrices", "confusion_matrix", "outliers_by_cell", "pairwise_from_design",
    "pairwise_tests", "rm_anova", "shapiro_by_cell",
]
