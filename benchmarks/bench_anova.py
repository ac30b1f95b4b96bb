"""Benchmark: the mm23 analysis and a large 3-way design, beside statsmodels AnovaRM; the
binomial GLMM beside statsmodels' variational Bayes.

Prints our times, statsmodels' on the same n=24 data in the same process, and the ratio.
Run: .venv/bin/python benchmarks/bench_anova.py   (or `make bench`)
"""

from __future__ import annotations

import platform
from pathlib import Path

import numpy as np
import pandas as pd
from statsmodels.stats.anova import AnovaRM
from timing import best_of  # benchmarks/timing.py (this script's folder is on sys.path)

from analysis import anova_from_design, build_design, pairwise_from_design, rm_anova
from analysis.glmm import glmm_binomial
from analysis.measures import cell_means, trial_scores
from analysis.plan import run_plan
from analysis.recognition import recognition_glmm
from analysis.simulate import simulate_raw
from emostudy.protocol import load_protocol

ROOT = Path(__file__).resolve().parents[1]
CBPP = ROOT.parent / "shared" / "stats-refs" / "glmm_cbpp_binomial.csv"
WITHIN = ["method", "character", "emotion"]


def main() -> None:
    protocol = load_protocol(ROOT / "protocols" / "mm23.yaml")
    raw = simulate_raw(protocol, n_participants=24, seed=7)
    raw["practice"] = raw["practice"].astype(bool)
    scores = trial_scores(raw, protocol)
    datasets = [
        cell_means(scores[scores.media == m], q, WITHIN)
        for m in ("video", "image")
        for q in ("recognition", "intensity", "appeal")
    ]

    def ours_anovas():
        # What `emostudy analyze` runs per dataset: validate once, ANOVA, post hoc.
        for d in datasets:
            design = build_design(d, "value", "participant_id", WITHIN)
            anova_from_design(design)
            pairwise_from_design(design, "method")

    def ours_rm_anova_only():
        for d in datasets:
            rm_anova(d, "value", "participant_id", WITHIN)

    def statsmodels_anovas():
        for d in datasets:
            AnovaRM(d, "value", "participant_id", within=WITHIN).fit()

    t_plan = best_of(lambda: run_plan(raw, protocol), repeat=3)
    t_ours = best_of(ours_anovas)
    t_rm = best_of(ours_rm_anova_only)
    t_sm = best_of(statsmodels_anovas, repeat=3)

    rng = np.random.default_rng(0)
    n = 1000
    cells = pd.MultiIndex.from_product([range(3), range(4), range(7)], names=WITHIN)
    big = pd.DataFrame(
        {
            "participant_id": np.repeat(np.arange(n), len(cells)),
            **{f: np.tile(cells.get_level_values(f), n) for f in WITHIN},
            "value": rng.normal(size=n * len(cells)) + np.repeat(rng.normal(size=n), len(cells)),
        }
    )
    t_big = best_of(lambda: rm_anova(big, "value", "participant_id", WITHIN), repeat=3)

    print(
        f"machine: {platform.processor() or platform.machine()}, "
        f"{__import__('os').cpu_count()} cores, Python {platform.python_version()}"
    )
    print(
        f"mm23 full plan (2 media x 3 measures RM + 3 mixed ANOVAs, all corrections, "
        f"post hocs, Shapiro/outliers per cell, confusion): {t_plan * 1e3:8.1f} ms"
    )
    print(f"6 RM ANOVAs (3-way, n=24) + Bonferroni post hocs, ours:      {t_ours * 1e3:8.1f} ms")
    print(f"6 RM ANOVAs (3-way, n=24), statsmodels AnovaRM (F, p only):  {t_sm * 1e3:8.1f} ms")
    print(f"6 RM ANOVAs (3-way, n=24), ours, rm_anova() alone:           {t_rm * 1e3:8.1f} ms")
    print(f"  ratio statsmodels / ours (with post hocs): {t_sm / t_ours:6.1f}x  (target >= 100x)")
    print(f"  ratio statsmodels / ours (rm_anova alone): {t_sm / t_rm:6.1f}x")
    print(
        f"3-way RM ANOVA, n={n} (84 cells, {len(big)} rows), ours:     {t_big * 1e3:8.1f} ms"
        f"  (target <= 1000 ms)"
    )
    print("statsmodels AnovaRM at n=1000: not run (needs ~52 GiB on this 3-way design)")
    _glmm(scores)


def _glmm(scores: pd.DataFrame) -> None:
    """The report's recognition model (video trials, n = 24, participants x stimuli
    crossed) by each SE route and by statsmodels' VB; cbpp as in R."""
    video = scores[scores.media == "video"]
    times = {
        se: best_of(
            lambda se=se: glmm_binomial(
                video.assign(recognition=video["recognition"].astype(float)),
                "recognition",
                ["method"],
                ["participant_id", "stimulus_id"],
                se=se,
            ),
            repeat=3,
        )
        for se in ("glmer", "exact", "rx")
    }
    t_vb = best_of(lambda: recognition_glmm(video, method="vb"), repeat=3)
    print(
        f"GLMM, recognition ~ method + (1|participant) + (1|stimulus), {len(video)} video trials:"
    )
    for se, t in times.items():
        print(f"  ours, Laplace, SEs by {se:5s}: {t * 1e3:8.1f} ms")
    print(
        f"  statsmodels BinomialBayesMixedGLM (VB): {t_vb * 1e3:8.1f} ms  "
        f"(ratio VB / ours-glmer {t_vb / times['glmer']:.2f}x)"
    )
    if CBPP.exists():
        cbpp = pd.read_csv(CBPP)
        t = best_of(lambda: glmm_binomial(cbpp, "y", ["period"], ["herd"]), repeat=3)
        se = glmm_binomial(cbpp, "y", ["period"], ["herd"]).fixed["se"].round(4).tolist()
        print(
            f"GLMM on lme4's cbpp (842 rows): {t * 1e3:8.1f} ms; SEs {se} "
            "(glmer prints [0.2312, 0.3032, 0.3228, 0.422])"
        )


if __name__ == "__main__":
    main()
