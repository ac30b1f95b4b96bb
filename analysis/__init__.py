"""Statistics for repeated-measures perceptual studies, from long-format data.

One function per statistic, tidy DataFrames out (pingouin's manner), numbers checked against
JASP, car, afex, ez, rstatix and statsmodels (tests/analysis/test_stats_refs.py). The names
below load their module on first use, so ``import analysis`` is cheap.
"""

from emostudy.lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    {
        "_design": ["Design", "DesignError", "build_design"],
        "anova": ["anova_from_design", "rm_anova"],
        "assumptions": ["outliers_by_cell", "shapiro_by_cell"],
        "confusion": ["confusion_matrices", "confusion_matrix"],
        "posthoc": ["adjust_pvalues", "pairwise_from_design", "pairwise_tests"],
    },
)
