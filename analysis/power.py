"""Power analysis by simulation: how many participants a study needs for its tests.

For each sample size, ``sims`` datasets are simulated with given true effects
(``analysis.simulate``) and put through the protocol's own analysis plan (``run_plan``,
the same code as ``emostudy analyze``). A test's power is the share of datasets in which
it is significant at the plan's alpha (the corrected p the report prints; Bonferroni-
adjusted p for post hocs).

The effects come from a file (``--effects``, as for ``emostudy simulate``) or from an
observed raw CSV (``--effect-from``: its means per media × method × measure become the
targets; the variance components keep their defaults, which the docs state).

>>> table = power_analysis(protocol, PAPER_EFFECTS, ns=[8, 12], sims=50)   # doctest: +SKIP
>>> table.query("test == 'method'")[["n", "measure", "split", "power"]]     # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.simulate import SimulationEffects, simulate_raw
from emostudy.progress import Progress
from emostudy.protocol import Protocol

__all__ = ["power_analysis", "effects_from_raw", "figure_power"]


def effects_from_raw(raw: pd.DataFrame, protocol: Protocol,
                     base: SimulationEffects | None = None) -> SimulationEffects:
    """Effects whose means per media × method × measure are those observed in ``raw``."""
    from analysis.plan import trial_scores

    base = base or SimulationEffects()
    scores = trial_scores(raw, protocol)
    kind_by = protocol.stimulus_kind_by
    means = {m: {k: dict(v) for k, v in d.items()} for m, d in base.means.items()}
    for (media, method), part in scores.groupby([kind_by, "method"], observed=True):
        for measure in ("recognition", "intensity", "appeal"):
            if measure not in part:
                continue
            value = float(part[measure].mean())
            if measure == "recognition":
                value = min(max(value, 0.01), 0.99)      # the simulator's logit needs (0, 1)
            else:
                q = protocol.question(measure)
                value = min(max(value, q.min + 0.05), q.max - 0.05)
            means.setdefault(str(media), {}).setdefault(measure, {})[str(method)] = value
    return replace(base, means=means)


def _p_values(job: tuple) -> list[dict]:
    """Worker: one simulated dataset through the plan → its tests' p values."""
    from analysis.plan import run_plan

    protocol, effects, n, seed = job
    raw = simulate_raw(protocol, n_participants=n, seed=seed, effects=effects)
    res = run_plan(raw, protocol, checks=False)
    out = []
    for a in res.anovas:
        split = ", ".join(f"{k}={v}" for k, v in a.split.items())
        for row in a.table.to_dict("records"):
            p = row.get("p_corrected")
            p = row["p"] if p is None or (isinstance(p, float) and np.isnan(p)) else p
            out.append({"analysis": a.spec_id, "measure": a.measure, "split": split,
                        "test": row["effect"], "p": float(p)})
        for row in a.posthoc.to_dict("records") if not a.posthoc.empty else []:
            out.append({"analysis": a.spec_id, "measure": a.measure, "split": split,
                        "test": f"{row['A']} vs {row['B']}", "p": float(row["p_adj"])})
    return out


def power_analysis(protocol: Protocol, effects: SimulationEffects, ns: Sequence[int],
                   sims: int = 500, seed: int = 0, workers: int | None = None,
                   progress: Progress | None = None) -> pd.DataFrame:
    """Power of every test of the plan at each n: one row per n × analysis × measure ×
    split × test, with ``power`` and its Monte Carlo SE."""
    from emostudy.parallel import run_jobs

    if sims < 1 or not ns or min(ns) < 2:
        raise ValueError("need sims >= 1 and sample sizes >= 2")
    jobs = [(protocol, effects, int(n), seed * 1_000_003 + k * 7919 + int(n))
            for n in ns for k in range(sims)]
    results = run_jobs(_p_values, jobs, workers, progress, "simulated studies")
    rows = []
    for (_, _, n, _), tests in zip(jobs, results, strict=True):
        for t in tests:
            rows.append({"n": n, **t})
    df = pd.DataFrame(rows)
    alpha = protocol.analysis.alpha
    df["significant"] = df["p"] < alpha
    keys = ["n", "analysis", "measure", "split", "test"]
    out = df.groupby(keys, sort=False)["significant"].agg(["mean", "count"]).reset_index()
    out = out.rename(columns={"mean": "power", "count": "sims"})
    out["mc_se"] = np.sqrt(out["power"] * (1 - out["power"]) / out["sims"])
    return out


def figure_power(table: pd.DataFrame, tests: Sequence[str] = ("method",),
                 analysis: str | None = None):
    """Power against n, one line per measure × split, for the chosen tests."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    part = table[table["test"].isin(tests)]
    if analysis:
        part = part[part["analysis"] == analysis]
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=100)
    for (measure, split, test), g in part.groupby(["measure", "split", "test"], sort=False):
        label = f"{measure} · {split}" if split else measure
        if len(tests) > 1:
            label += f" · {test}"
        low = np.minimum(1.96 * g["mc_se"], g["power"])
        high = np.minimum(1.96 * g["mc_se"], 1 - g["power"])
        ax.errorbar(g["n"], g["power"], yerr=[low, high], marker="o", capsize=3, label=label)
    ax.axhline(0.8, color="0.6", lw=0.8, ls="--")
    ax.set_xticks(sorted(part["n"].unique()))
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("participants (total)")
    ax.set_ylabel("power")
    ax.set_title("Power of the method main effect" if tuple(tests) == ("method",) else "Power")
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return fig


def write_power(table: pd.DataFrame, out: str | Path) -> Path:
    """``out/power.csv`` and ``out/power.png|svg`` (the folder replaced whole)."""
    from analysis.figures import save_figure
    from emostudy.atomic import atomic_directory

    out = Path(out)
    with atomic_directory(out) as tmp:
        table.to_csv(tmp / "power.csv", index=False)
        save_figure(figure_power(table, analysis=table["analysis"].iloc[0]), tmp / "power")
    return out
