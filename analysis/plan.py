"""Run a protocol's analysis plan on a raw trial table: every ANOVA, post hoc, assumption
check, descriptive and confusion matrix the report shows, as tidy tables."""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import pandas as pd

from analysis._design import DesignError, build_design
from analysis.anova import anova_from_design
from analysis.assumptions import outliers_by_cell, shapiro_by_cell
from analysis.confusion import confusion_matrix
from analysis.measures import catch_results, cell_means, trial_scores
from analysis.posthoc import pairwise_from_design
from emostudy.progress import Progress, track
from emostudy.protocol import RESPONSES, Protocol
from emostudy.vocabulary import HUMAN

__all__ = ["AnovaResult", "StudyResults", "run_plan", "exclusions", "plan_analyses"]


@dataclass
class AnovaResult:
    spec_id: str
    title: str
    measure: str
    split: dict
    within: tuple
    between: tuple
    n_subjects: int
    dropped: tuple
    table: pd.DataFrame
    posthoc: pd.DataFrame
    shapiro: pd.DataFrame
    outliers: pd.DataFrame

    @property
    def label(self) -> str:
        split = ", ".join(f"{k}={v}" for k, v in self.split.items())
        return f"{self.spec_id} · {self.measure}" + (f" · {split}" if split else "")


@dataclass
class StudyResults:
    protocol: Protocol
    scores: pd.DataFrame
    anovas: list[AnovaResult] = field(default_factory=list)
    descriptives: pd.DataFrame = field(default_factory=pd.DataFrame)  # filled by run_plan
    figure_summary: pd.DataFrame = field(default_factory=pd.DataFrame)
    confusion: dict[tuple, pd.DataFrame] = field(default_factory=dict)
    # (analysis id, split text) → (GlmmFit, comparison with the ANOVA's post hocs)
    glmm: dict[tuple[str, str], tuple] = field(default_factory=dict)
    # participant_id, reason: who the protocol's quality rule left out, before any analysis
    exclusions: pd.DataFrame = field(
        default_factory=lambda: pd.DataFrame(columns=["participant_id", "reason"])
    )


def exclusions(
    scores: pd.DataFrame, protocol: Protocol, catch: pd.DataFrame | None = None
) -> pd.DataFrame:
    """The participants the protocol's quality rule excludes, with the reason in words:
    the share of measured trials answered faster than ``min_rt_ms`` or slower than
    ``max_rt_ms``, and more than ``max_catch_failures`` failed catch trials (``catch``, from
    :func:`analysis.measures.catch_results`)."""
    q = protocol.quality
    reasons: dict[str, list[str]] = {}
    if q.min_rt_ms is not None or q.max_rt_ms is not None:
        rt = scores["rt_ms"].astype(float)
        out_of_time = pd.Series(False, index=scores.index)
        if q.min_rt_ms is not None:
            out_of_time |= rt < q.min_rt_ms
        if q.max_rt_ms is not None:
            out_of_time |= rt > q.max_rt_ms
        share = out_of_time.groupby(scores["participant_id"], sort=False).mean()
        bounds = " – ".join(
            f"{v:g} ms" if v is not None else "…" for v in (q.min_rt_ms, q.max_rt_ms)
        )
        for pid, sh in share.items():
            if sh > q.max_share_out_of_time:
                reasons.setdefault(pid, []).append(
                    f"{sh:.0%} of measured trials outside {bounds} "
                    f"(more than {q.max_share_out_of_time:.0%})"
                )
    if catch is not None and not catch.empty:
        for pid, rows in catch.groupby("participant_id", sort=False):
            failed = rows.loc[~rows["passed"].astype(bool), "catch_id"].tolist()
            if len(failed) > q.max_catch_failures:
                reasons.setdefault(pid, []).append(
                    f"failed {len(failed)} of {len(rows)} catch trials ({', '.join(failed)}; "
                    f"{q.max_catch_failures} allowed)"
                )
    return pd.DataFrame(
        [{"participant_id": pid, "reason": "; ".join(r)} for pid, r in reasons.items()],
        columns=["participant_id", "reason"],
    )


def plan_analyses(protocol: Protocol):
    """Every (ANOVA spec, measure, split) the plan runs, in the report's order."""
    for spec in protocol.analysis.anovas:
        splits = [
            dict(zip(spec.split_by, combo, strict=True))
            for combo in itertools.product(*[protocol.levels(f) for f in spec.split_by])
        ] or [{}]
        for measure in protocol.analysis.measures:
            for split in splits:
                yield spec, measure, split


def run_plan(
    raw: pd.DataFrame,
    protocol: Protocol,
    drop_incomplete: bool = False,
    progress: Progress | None = None,
    checks: bool = True,
) -> StudyResults:
    """All analyses of ``protocol.analysis`` on validated raw trials (see emostudy.rawcsv).

    ``checks=False`` skips the assumption checks (Shapiro–Wilk, outliers), for the
    thousands of simulated datasets of a power analysis.
    """
    plan = protocol.analysis
    scores = trial_scores(raw, protocol)
    if scores.empty:
        raise DesignError(
            f"no measured trials to analyse: the {len(raw)} rows are practice or catch trials"
        )
    excluded = exclusions(scores, protocol, catch_results(raw, protocol))
    scores = scores[~scores["participant_id"].isin(excluded["participant_id"])]
    if scores.empty:
        raise DesignError(
            f"no participant is left to analyse: the quality rules exclude all "
            f"{len(excluded)} ({'; '.join(excluded['reason'].astype(str).unique()[:3])})"
        )
    results = StudyResults(protocol=protocol, scores=scores, exclusions=excluded)
    kind_by = protocol.stimulus_kind_by
    jobs = list(plan_analyses(protocol))
    for spec, measure, split in track(jobs, progress, "analysing"):
        part = scores
        for f, level in split.items():
            part = part[part[f] == level]
        if part.empty:
            continue
        between = tuple(spec.between)
        long = cell_means(
            part,
            measure,
            spec.within,
            roles=spec.roles,
            between=tuple(dict.fromkeys((kind_by, *between))),
        )
        for f in (*spec.within, *between):
            long[f] = pd.Categorical(long[f], categories=list(protocol.levels(f)))
        design = build_design(
            long,
            dv="value",
            subject="participant_id",
            within=spec.within,
            between=between,
            drop_incomplete=drop_incomplete,
        )
        table = anova_from_design(design, correction=plan.correction, ss_type=plan.ss_type)
        posthoc = [
            pairwise_from_design(design, effect=e, padjust=plan.posthoc.adjust, alpha=plan.alpha)
            for e in plan.posthoc.effects
            if e in design.within + design.between
        ]
        kept = long[long["participant_id"].isin(design.subjects)]
        results.anovas.append(
            AnovaResult(
                spec_id=spec.id,
                title=spec.title,
                measure=measure,
                split=split,
                within=tuple(spec.within),
                between=between,
                n_subjects=design.n_subjects,
                dropped=design.dropped,
                table=table,
                posthoc=pd.concat(posthoc, ignore_index=True) if posthoc else pd.DataFrame(),
                shapiro=shapiro_by_cell(
                    kept, "value", "participant_id", spec.within, between, alpha=plan.alpha
                )
                if checks
                else pd.DataFrame(),
                outliers=outliers_by_cell(kept, "value", "participant_id", spec.within, between)
                if checks
                else pd.DataFrame(),
            )
        )

    if checks:
        _recognition_models(results)
    measures = list(plan.measures)
    per_person = (
        scores.groupby(["participant_id", kind_by, "role", "method"], observed=True)[measures]
        .mean()
        .reset_index()
    )
    desc = per_person.melt(
        id_vars=["participant_id", kind_by, "role", "method"],
        value_vars=measures,
        var_name="measure",
    )
    desc["role"] = desc["role"].where(desc["role"] == HUMAN, "character")
    results.descriptives = (
        desc.groupby([kind_by, "measure", "role", "method"], observed=True)["value"]
        .agg(n="count", mean="mean", sd="std")
        .reset_index()
    )

    x, hue = plan.figure_x, plan.figure_hue
    chars = scores[scores["role"] != HUMAN]
    fig = chars.groupby(["participant_id", kind_by, x, hue], observed=True)[measures].mean()
    fig = fig.reset_index().melt(
        id_vars=["participant_id", kind_by, x, hue], value_vars=measures, var_name="measure"
    )
    results.figure_summary = (
        fig.groupby([kind_by, "measure", x, hue], observed=True)["value"]
        .agg(mean="mean", sd="std")
        .reset_index()
    )

    by = list(plan.confusion_by)
    first = next(m for m in plan.measures.values() if m.kind == "match")
    assert first.target and first.column  # a match measure has both (validated)
    for key, part in scores.groupby(by, sort=False, observed=True):
        results.confusion[key if isinstance(key, tuple) else (key,)] = confusion_matrix(
            part, first.target, first.column, protocol.levels(first.target), RESPONSES
        )
    return results


def _recognition_models(results: StudyResults) -> None:
    """The logistic mixed model of recognition for each split of each within-subject
    analysis of the match measure (beside its ANOVA)."""
    from analysis.recognition import compare_with_anova, recognition_glmm

    protocol = results.protocol
    plan = protocol.analysis
    match = [k for k, m in plan.measures.items() if m.kind == "match"]
    if not match or "method" not in protocol.factors:
        return
    scores = results.scores
    for res in results.anovas:
        if res.measure != match[0] or res.between or "method" not in res.within:
            continue
        spec = next(s for s in plan.anovas if s.id == res.spec_id)
        part = scores[scores["role"].isin(spec.roles)]
        for f, level in res.split.items():
            part = part[part[f] == level]
        split = ", ".join(f"{k}={v}" for k, v in res.split.items())
        try:
            fit = recognition_glmm(
                part,
                "method",
                reference=protocol.levels("method")[0],
                outcome=match[0],
                levels=list(protocol.levels("method")),
            )
        except DesignError as exc:
            # A small or degenerate study (e.g. a method never recognised): the report says
            # why there is no model, the ANOVAs stand.
            results.glmm[(res.spec_id, split)] = (None, str(exc))
            continue
        post = (
            res.posthoc[res.posthoc["effect"] == "method"]
            if (not res.posthoc.empty and "effect" in res.posthoc)
            else res.posthoc
        )
        results.glmm[(res.spec_id, split)] = (fit, compare_with_anova(fit, post, plan.alpha))
