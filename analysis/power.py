"""Power analysis by simulation: how many participants a study needs for its tests.

For each sample size, ``sims`` datasets are simulated with given true effects
(``analysis.simulate``) and put through the protocol's analysis plan. A test's power is the
share of datasets in which it is significant at the plan's alpha (the corrected p the report
prints; Bonferroni-adjusted p for post hocs).

Every simulated dataset of one sample size has the same design, so the plan runs on all of
them at once: their cell means form one array per analysis (simulations × participants ×
cells), and the sums of squares, ε, Mauchly's tests and post hocs are batched array
operations (``anova_batch``, ``pairwise_batch``). The p values are those of ``run_plan`` on
each dataset's raw table, the code of ``emostudy analyze`` (``batch=False`` runs that path;
the tests check the two agree).

The effects come from a file (``--effects``, as for ``emostudy simulate``) or from an
observed raw CSV (``--effect-from``: its means per media × method × measure become the
targets; the variance components keep their defaults, which the docs state).

>>> from analysis.simulate import PAPER_EFFECTS
>>> from emostudy.protocol import load_protocol
>>> protocol = load_protocol("protocols/mm23.yaml")
>>> table = power_analysis(protocol, PAPER_EFFECTS, ns=[8, 12], sims=20, seed=1, workers=1)
>>> rec = table.query("test == 'method' and measure == 'recognition'")
>>> print(rec[["n", "split", "power"]].to_string(index=False))   # per media, then mixed
 n       split  power
 8 media=video   0.95
 8 media=image   1.00
 8               1.00
12 media=video   1.00
12 media=image   1.00
12               1.00

"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.simulate import SimulationEffects, simulate_raw, simulate_study
from emostudy.progress import Progress
from emostudy.protocol import Protocol

__all__ = ["power_analysis", "effects_from_raw", "figure_power"]


def effects_from_raw(
    raw: pd.DataFrame, protocol: Protocol, base: SimulationEffects | None = None
) -> SimulationEffects:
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
                value = min(max(value, 0.01), 0.99)  # the simulator's logit needs (0, 1)
            else:
                q = protocol.question(measure)
                value = min(max(value, q.scale[0] + 0.05), q.scale[1] - 0.05)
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
            out.append(
                {
                    "analysis": a.spec_id,
                    "measure": a.measure,
                    "split": split,
                    "test": row["effect"],
                    "p": float(p),
                }
            )
        for row in a.posthoc.to_dict("records") if not a.posthoc.empty else []:
            out.append(
                {
                    "analysis": a.spec_id,
                    "measure": a.measure,
                    "split": split,
                    "test": f"{row['A']} vs {row['B']}",
                    "p": float(row["p_adj"]),
                }
            )
    return out


def _trial_values(trials: dict, study, measure) -> list[np.ndarray]:
    """Each participant's values of a plan measure over the condition's measured trials
    (``trials[condition]``), in the protocol's trial order (the simulator keeps the
    presented order)."""
    from emostudy.protocol import RESPONSES

    out = []
    for p, cond in enumerate(study.conditions):
        shown = slice(1, None)  # the practice trial is not analysed
        if measure.kind == "match":
            if (measure.column, measure.target) != ("response_expression", "emotion"):
                raise ValueError(
                    f"power simulates response_expression against emotion; "
                    f"measure {measure.column} vs {measure.target} is not"
                )
            target = np.array([RESPONSES.index(t.emotion) for t in trials[cond]])
            values = (study.responses[p][shown] == target[study.order[p]]).astype(float)
        elif measure.column in ("intensity", "appeal"):
            values = getattr(study, measure.column)[p][shown].astype(float)
        else:
            raise ValueError(f"power simulates intensity and appeal; not {measure.column}")
        in_order = np.empty_like(values)
        in_order[study.order[p]] = values
        out.append(in_order)
    return out


def _design_template(protocol: Protocol, trials: dict, spec, split: dict, conditions: list[str]):
    """The design of one analysis for participants in ``conditions`` (their trial values →
    cells by an averaging matrix per condition): (Design with Y unset, subject rows, the
    averaging matrices)."""
    from analysis._design import Design

    within = tuple(spec.within)
    within_levels = tuple(tuple(protocol.levels(f)) for f in within)
    between = tuple(spec.between)
    between_levels = tuple(tuple(protocol.levels(f)) for f in between)
    kind_by = protocol.stimulus_kind_by
    if any(f != kind_by for f in between):
        raise ValueError(
            f"power simulates one between factor, {kind_by}; the analysis "
            f"{spec.id} has {list(between)}"
        )
    rows = [i for i, c in enumerate(conditions) if split.get(kind_by, c) == c]
    k = int(np.prod([len(lv) for lv in within_levels])) if within else 1
    average = {}
    for c in sorted(set(conditions)):
        A = np.zeros((len(trials[c]), k))
        for j, t in enumerate(trials[c]):
            if t.role not in spec.roles or any(
                getattr(t, f) != v for f, v in split.items() if f != kind_by
            ):
                continue
            cell = (
                np.ravel_multi_index(
                    [lv.index(getattr(t, f)) for f, lv in zip(within, within_levels, strict=True)],
                    [len(lv) for lv in within_levels],
                )
                if within
                else 0
            )
            A[j, cell] = 1.0
        A /= np.maximum(A.sum(0), 1)
        average[c] = A
    between_cells = tuple(itertools.product(*between_levels)) if between else ((),)
    group = np.array(
        [between_cells.index((conditions[i],)) if between else 0 for i in rows], dtype=np.int64
    )
    design = Design(
        dv="value",
        subject="participant_id",
        within=within,
        between=between,
        within_levels=within_levels,
        between_levels=between_levels,
        subjects=tuple(rows),
        Y=np.zeros((len(rows), k)),
        group=group,
        between_cells=between_cells,
    )
    return design, rows, average


def _p_values_batch(job: tuple) -> list[list[dict]]:
    """Worker: simulated studies of one sample size through the plan at once → per study
    its tests' p values (as :func:`_p_values` gives them one study at a time)."""
    from analysis.anova import anova_batch
    from analysis.plan import plan_analyses
    from analysis.posthoc import pairwise_batch
    from analysis.simulate import _calibrate

    protocol, effects, n, seeds = job
    plan = protocol.analysis
    cal = _calibrate(protocol, effects)
    levels = protocol.levels(protocol.stimulus_kind_by)
    trials = {c: protocol.trials(c) for c in levels}
    studies = [simulate_study(protocol, n, s, effects, cal) for s in seeds]
    # The tests do not depend on the participants' order: each study's participants are
    # taken condition by condition, so that studies with the same numbers per condition
    # (all of one n, when the assignment balances) share one design and one batch.
    out: list[list[dict]] = [[] for _ in seeds]
    by_assignment: dict[tuple, list[int]] = {}
    order = []
    for i, st in enumerate(studies):
        rank = [levels.index(c) for c in st.conditions]
        order.append(sorted(range(n), key=rank.__getitem__))
        by_assignment.setdefault(tuple(st.conditions[p] for p in order[i]), []).append(i)
    values = {}
    for i, st in enumerate(studies):
        for m in plan.measures:
            per = _trial_values(trials, st, plan.measures[m])
            values[i, m] = [per[p] for p in order[i]]
    for spec, measure, split in plan_analyses(protocol):
        for conditions, members in by_assignment.items():
            design, rows, average = _design_template(
                protocol, trials, spec, split, list(conditions)
            )
            Y = np.stack(
                [
                    np.stack([values[i, measure][r] @ average[conditions[r]] for r in rows])
                    for i in members
                ]
            )
            label = ", ".join(f"{k}={v}" for k, v in split.items())
            tests = anova_batch(design, Y, plan.correction, plan.ss_type)
            for e in plan.posthoc.effects:
                if e in design.within + design.between:
                    tests.update(pairwise_batch(design, Y, e, plan.posthoc.adjust))
            for j, i in enumerate(members):
                out[i].extend(
                    {
                        "analysis": spec.id,
                        "measure": measure,
                        "split": label,
                        "test": name,
                        "p": float(p[j]),
                    }
                    for name, p in tests.items()
                )
    return out


def power_analysis(
    protocol: Protocol,
    effects: SimulationEffects,
    ns: Sequence[int],
    sims: int = 500,
    seed: int = 0,
    workers: int | None = None,
    progress: Progress | None = None,
    batch: bool = True,
) -> pd.DataFrame:
    """Power of every test of the plan at each n: one row per n × analysis × measure ×
    split × test, with ``power`` and its Monte Carlo SE. ``batch=False`` puts each study
    through ``run_plan`` on its raw table instead (the same p values, slower)."""
    from emostudy.parallel import run_jobs

    if sims < 1 or not ns or min(ns) < 2:
        raise ValueError("need sims >= 1 and sample sizes >= 2")
    ns = list(dict.fromkeys(int(n) for n in ns))
    seeds = [(n, seed * 1_000_003 + k * 7919 + n) for n in ns for k in range(sims)]
    if batch:
        chunk = 50  # studies per job: batched, yet spread over the workers
        per_n = [[s for m, s in seeds if m == n] for n in ns]
        jobs: list[tuple] = [
            (protocol, effects, n, ss[i : i + chunk])
            for n, ss in zip(ns, per_n, strict=True)
            for i in range(0, len(ss), chunk)
        ]
        results = [
            tests
            for part in run_jobs(
                _p_values_batch, jobs, workers, progress, "batches of 50 simulated studies"
            )
            for tests in part
        ]
    else:
        jobs = [(protocol, effects, n, s) for n, s in seeds]
        results = run_jobs(_p_values, jobs, workers, progress, "simulated studies")
    rows = []
    for (n, _), tests in zip(seeds, results, strict=True):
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


def figure_power(
    table: pd.DataFrame, tests: Sequence[str] = ("method",), analysis: str | None = None
):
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
