"""Write a study's results as a report folder: index.html (tables, the paper's sentences,
figures embedded), anova.json, CSV tables and the figures. Whole or not at all."""

from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.apa import apa_f, fmt_num, fmt_p
from analysis.figures import figure_confusion, figure_means, save_figure
from analysis.plan import AnovaResult, StudyResults
from emostudy import __version__
from emostudy.atomic import atomic_directory
from emostudy.rawcsv import csv_text
from emostudy.vocabulary import HUMAN

__all__ = ["write_report", "effects_json", "to_jsonable"]

JSON_EFFECT_KEYS = [
    "effect",
    "df1",
    "df2",
    "SS",
    "MS",
    "F",
    "p",
    "np2",
    "ges",
    "sphericity",
    "mauchly_W",
    "mauchly_chi2",
    "mauchly_df",
    "mauchly_p",
    "eps_gg",
    "eps_hf",
    "eps_lb",
    "df1_gg",
    "df2_gg",
    "p_gg",
    "df1_hf",
    "df2_hf",
    "p_hf",
    "correction",
    "df1_corrected",
    "df2_corrected",
    "p_corrected",
]


def to_jsonable(value):
    """NaN/inf/NA → None; numpy scalars → Python."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_jsonable(v) for v in value]
    if value is pd.NA or value is None:
        return None
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def effects_json(table: pd.DataFrame) -> list[dict]:
    """ANOVA rows as the documented JSON objects (a missing quantity is null)."""
    return [to_jsonable({k: row[k] for k in JSON_EFFECT_KEYS}) for row in table.to_dict("records")]


def _table_html(df: pd.DataFrame, digits: int = 3) -> str:
    def cell(v):
        if isinstance(v, float | np.floating):
            return "" if math.isnan(v) else fmt_num(float(v), digits, leading_zero=True)
        return html.escape(str(v))

    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in df.columns)
    body = "".join(
        "<tr>" + "".join(f"<td>{cell(v)}</td>" for v in row) + "</tr>"
        for row in df.itertuples(index=False)
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _sentences(res: AnovaResult, alpha: float) -> str:
    """The paper's way of reporting: the method main effect, its post hocs, interactions."""
    t = res.table.set_index("effect")
    parts = []
    for effect in t.index:
        row = t.loc[effect].to_dict()
        verdict = "was significant" if row["p_corrected"] < alpha else "was not significant"
        name = effect.replace(":", " × ")
        kind = "interaction" if ":" in effect else "main effect"
        parts.append(f"The {kind} of {html.escape(name)} {verdict}, {html.escape(apa_f(row))}.")
    if not res.posthoc.empty:
        adj = res.posthoc["adjust"].iloc[0].capitalize()
        pairs = "; ".join(
            f"{html.escape(r.A)} vs {html.escape(r.B)}: M<sub>diff</sub> = "
            f"{fmt_num(r.mean_diff, leading_zero=True)}, "
            f"{html.escape(fmt_p(r.p_adj))}"
            for r in res.posthoc.itertuples()
        )
        parts.append(
            f"{adj} post-hoc comparisons ({html.escape(res.posthoc['effect'].iloc[0])}): {pairs}."
        )
    return " ".join(parts)


def _png_tag(path: Path, alt: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode()
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


CSS = """body{font:14px/1.45 system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;
color:#222}table{border-collapse:collapse;margin:.5em 0 1.2em;font-size:12px}
td,th{border-bottom:1px solid #ddd;padding:2px 6px;text-align:right}th{background:#f4f4f4}
td:first-child,th:first-child{text-align:left}img{max-width:100%}h2{margin-top:2em}
.apa{background:#f8f8f2;padding:.6em .9em;border-left:3px solid #0072B2}
.note{color:#555;font-size:12px}"""


def _paper_section(results: StudyResults, tmp: Path) -> str:
    """For the paper's protocol: our means and method effects beside the paper's (also as
    tables/paper_comparison.csv). Empty for other protocols."""
    from analysis.paper import paper_comparison

    protocol = results.protocol
    if protocol.id != "mm23":
        return ""
    kind_by = protocol.stimulus_kind_by
    tests = {}
    for res in results.anovas:
        if kind_by in res.split and "method" in res.within and not res.between:
            row = res.table[res.table["effect"] == "method"]
            if len(row):
                tests[(res.split[kind_by], res.measure)] = apa_f(row.iloc[0].to_dict())
    table = paper_comparison(results.descriptives, tests, kind_by)
    _write_table(table, tmp / "tables" / "paper_comparison.csv")
    return (
        "<h2>Beside the paper</h2><p class='note'>The paper's means per method (section "
        "5.5) and the main effect of method in each media condition's repeated-measures "
        "ANOVA, beside ours from this file. The paper's participants were people; ours "
        "may be bots (see how the data were made).</p>" + _table_html(table)
    )


def _glmm_section(results: StudyResults, tmp: Path) -> str:
    """The logistic mixed models of recognition, and where they agree with the ANOVA."""
    if not results.glmm:
        return ""
    parts = [
        "<h2>Recognition as a logistic mixed model</h2><p class='note'>Trial-level "
        "model: logit P(recognised) ~ method, crossed random intercepts for participants "
        "and stimuli, fitted by the Laplace approximation as lme4's glmer "
        "(<code>emostudy glmm</code>; Wald SEs from the Hessian of glmer's deviance "
        "function, as glmer computes them). "
        "Estimates are log-odds against the first method; a contrast's 95 % Wald "
        "interval either excludes 0 or not.</p>"
    ]
    for (spec_id, split), (fit, cmp) in results.glmm.items():
        title = f"<h3>{html.escape(spec_id)}{' — ' + html.escape(split) if split else ''}</h3>"
        if fit is None:  # cmp is the reason the model was not fitted
            parts.append(f"{title}<p class='note'>Not fitted: {html.escape(cmp)}</p>")
            continue
        stem = f"glmm_{spec_id}" + (f"_{split.split('=')[-1]}" if split else "")
        _write_table(fit.terms, tmp / "tables" / f"{stem}_terms.csv")
        _write_table(cmp, tmp / "tables" / f"{stem}_vs_anova.csv")
        known = cmp[cmp["agree"].notna()]
        agree = int(known["agree"].sum())
        differ = [f"{r['A']} vs {r['B']}" for r in known.to_dict("records") if not r["agree"]]
        verdict = (
            f"The model agrees with the ANOVA's Bonferroni post hocs on {agree} of "
            f"{len(known)} pairs" + (f"; it disagrees on {', '.join(differ)}." if differ else ".")
        )
        parts.append(
            f"{title}<p class='apa'>{html.escape(verdict)}</p>"
            f"<p class='note'>{fit.n_trials} trials, {fit.n_participants} participants,"
            f" {fit.n_stimuli} stimuli; SEs by the {html.escape(fit.se_route)} "
            "route.</p>" + _table_html(fit.terms) + _table_html(cmp) + _table_html(fit.variance)
        )
    return "".join(parts)


def write_report(results: StudyResults, out_dir: str | Path, source: dict) -> Path:
    """Write the report folder for ``results``; ``source`` describes the input (path, sha256)."""
    out_dir = Path(out_dir)
    with atomic_directory(out_dir) as tmp:
        (tmp / "tables").mkdir()
        (tmp / "figures").mkdir()
        _figures(results, tmp)
        _tables(results, tmp)
        analyses_json, sections = _anova_sections(results, tmp)
        protocol, plan = results.protocol, results.protocol.analysis
        report = {
            "schema": "emostudy.analysis/1",
            "emostudy_version": __version__,
            "protocol": {"id": protocol.id, "version": protocol.version},
            "input": source,
            "correction": plan.correction,
            "ss_type": plan.ss_type,
            "analyses": analyses_json,
            "exclusions": to_jsonable(results.exclusions.to_dict("records")),
            "descriptives": to_jsonable(results.descriptives.to_dict("records")),
        }
        (tmp / "anova.json").write_text(
            json.dumps(report, indent=1, ensure_ascii=False) + "\n", encoding="utf-8"
        )
        page = _page(
            results,
            source,
            sections,
            _paper_section(results, tmp),
            _glmm_section(results, tmp),
            tmp,
        )
        (tmp / "index.html").write_text(page, encoding="utf-8")
    return out_dir / "index.html"


def _labels(protocol):
    """(measure labels, each measure's axis limits, method labels) for the figures."""
    plan = protocol.analysis
    measure_labels = {k: m.label for k, m in plan.measures.items()}
    limits = {
        k: (0.0, 1.0) if m.kind == "match" else protocol.question(m.column).scale
        for k, m in plan.measures.items()
    }
    method_labels = {
        lv: protocol.factors["method"].labels.get(lv, {}).get("en", lv)
        for lv in protocol.levels("method")
    } | {HUMAN: "Human"}
    return measure_labels, limits, method_labels


def _figures(results: StudyResults, tmp: Path) -> None:
    """Figures 4 (means ± SD) and 5 (confusion matrices), PNG and SVG."""
    protocol = results.protocol
    plan, kind_by = protocol.analysis, protocol.stimulus_kind_by
    measure_labels, limits, method_labels = _labels(protocol)
    fig4 = figure_means(
        results.figure_summary,
        measure_labels,
        panels=protocol.levels(kind_by),
        x_levels=protocol.levels(plan.figure_x),
        hue_levels=protocol.levels(plan.figure_hue),
        hue_labels=method_labels,
        limits=limits,
        panel_factor=kind_by,
        x=plan.figure_x,
        hue=plan.figure_hue,
    )
    save_figure(fig4, tmp / "figures" / "figure4_means")
    conf_cols = [HUMAN, *protocol.levels("method")]
    fig5 = figure_confusion(
        results.confusion, rows=protocol.levels(kind_by), cols=conf_cols, col_labels=method_labels
    )
    save_figure(fig5, tmp / "figures" / "figure5_confusion")


def _write_table(df: pd.DataFrame, path: Path) -> None:
    """A table of the report as CSV, its text cells safe for spreadsheets (a participant id
    such as ``=1+1`` is not run as a formula: ``emostudy.rawcsv.csv_text``)."""
    path.write_text(csv_text(df), encoding="utf-8")


def _tables(results: StudyResults, tmp: Path) -> None:
    """The descriptives, Figure 4's means and the confusion matrices as CSV."""
    _write_table(results.descriptives, tmp / "tables" / "descriptives.csv")
    _write_table(results.figure_summary, tmp / "tables" / "figure4_means.csv")
    conf_rows = []
    for key, m in results.confusion.items():
        long = m.reset_index().melt(id_vars="intended", var_name="perceived", value_name="percent")
        for f, v in zip(results.protocol.analysis.confusion_by, key, strict=True):
            long[f] = v
        conf_rows.append(long)
    _write_table(pd.concat(conf_rows), tmp / "tables" / "confusion.csv")


def _anova_sections(results: StudyResults, tmp: Path) -> tuple[list[dict], list[str]]:
    """Each ANOVA's tables (CSV), its JSON record and its HTML section."""
    plan = results.protocol.analysis
    measure_labels = _labels(results.protocol)[0]
    analyses_json, sections = [], []
    for i, res in enumerate(results.anovas):
        stem = f"{i + 1:02d}_{res.spec_id}_{res.measure}" + "".join(
            f"_{v}" for v in res.split.values()
        )
        _write_table(res.table, tmp / "tables" / f"{stem}_anova.csv")
        if not res.posthoc.empty:
            _write_table(res.posthoc, tmp / "tables" / f"{stem}_posthoc.csv")
        _write_table(res.shapiro, tmp / "tables" / f"{stem}_shapiro.csv")
        _write_table(res.outliers, tmp / "tables" / f"{stem}_outliers.csv")
        analyses_json.append(
            to_jsonable(
                {
                    "id": res.spec_id,
                    "title": res.title,
                    "measure": res.measure,
                    "split": res.split,
                    "within": list(res.within),
                    "between": list(res.between),
                    "n_subjects": res.n_subjects,
                    "dropped": list(res.dropped),
                    "effects": effects_json(res.table),
                    "posthoc": res.posthoc.to_dict("records") if not res.posthoc.empty else [],
                    "shapiro_cells_below_alpha": int((res.shapiro["p"] < plan.alpha).sum()),
                    "cells": len(res.shapiro),
                    "outliers": int(len(res.outliers)),
                    "extreme_outliers": int(res.outliers["is_extreme"].sum())
                    if len(res.outliers)
                    else 0,
                }
            )
        )
        sections.append(_anova_html(res, plan.alpha, measure_labels[res.measure]))
    return analyses_json, sections


def _anova_html(res, alpha: float, measure_label: str) -> str:
    shown = res.table[
        [
            "effect",
            "df1",
            "df2",
            "F",
            "p",
            "np2",
            "ges",
            "sphericity",
            "mauchly_W",
            "mauchly_p",
            "eps_gg",
            "eps_hf",
            "correction",
            "p_corrected",
        ]
    ].copy()
    shown.insert(1, "APA", [apa_f(r) for r in res.table.to_dict("records")])
    n_sw = int((res.shapiro["p"] < alpha).sum())
    split_txt = " — " + html.escape(", ".join(map(str, res.split.values()))) if res.split else ""
    dropped_txt = (
        f"; dropped (incomplete): {html.escape(str(list(res.dropped)))}" if res.dropped else ""
    )
    return (
        f"<h3>{html.escape(res.title)} — {html.escape(measure_label)}"
        f"{split_txt}"
        f"</h3><p class='apa'>{_sentences(res, alpha)}</p>"
        f"{_table_html(shown)}"
        + (
            _table_html(
                res.posthoc[
                    ["A", "B", "mean_diff", "SE", "t", "df", "p_unc", "p_adj", "ci_low", "ci_high"]
                ]
            )
            if not res.posthoc.empty
            else ""
        )
        + f"<p class='note'>n = {res.n_subjects} participants"
        f"{dropped_txt}."
        f" Shapiro–Wilk p &lt; {fmt_num(alpha)} in {n_sw} of {len(res.shapiro)} cells;"
        f" {len(res.outliers)} boxplot outliers"
        f" ({int(res.outliers['is_extreme'].sum()) if len(res.outliers) else 0} extreme)."
        f" * = Greenhouse–Geisser corrected (Mauchly p &lt; .05 or not testable).</p>"
    )


def _exclusions_html(results: StudyResults) -> str:
    """The exclusion step: the protocol's quality rules and who they left out, and why."""
    q = results.protocol.quality
    rules = []
    if q.min_rt_ms is not None or q.max_rt_ms is not None:
        rules.append(
            f"more than {q.max_share_out_of_time:.0%} of the measured trials "
            f"answered in under {q.min_rt_ms or 0:g} ms or over "
            f"{q.max_rt_ms if q.max_rt_ms is not None else float('inf'):g} ms"
        )
    if q.catch_trials:
        rules.append(
            f"more than {q.max_catch_failures} of the {len(q.catch_trials)} catch "
            f"trials ({', '.join(c.id for c in q.catch_trials)}) not answered as "
            "instructed"
        )
    if not rules:
        return (
            "<p class='note'>Exclusions: the protocol sets no quality rule; every "
            "participant of the file is analysed.</p>"
        )
    ex = results.exclusions
    rule = "a participant is excluded for " + "; or for ".join(rules)
    if ex.empty:
        return f"<h2>Exclusions</h2><p class='note'>Rule: {html.escape(rule)}. None.</p>"
    return (
        f"<h2>Exclusions</h2><p class='note'>Rule: {html.escape(rule)}. "
        f"{len(ex)} participant(s) excluded from every analysis:</p>{_table_html(ex)}"
    )


def _page(
    results: StudyResults, source: dict, sections: list[str], comparison: str, glmm: str, tmp: Path
) -> str:
    protocol = results.protocol
    wide = results.descriptives.pivot_table(
        index=[protocol.stimulus_kind_by, "method"], columns="measure", values="mean", observed=True
    ).reset_index()
    return f"""<!doctype html><html lang="en"><head><meta charset="utf-8">
<title>emostudy report — {html.escape(protocol.id)}</title><style>{CSS}</style></head><body>
<h1>{html.escape(protocol.title)}</h1>
<p class="note">Protocol {html.escape(protocol.id)} v{html.escape(protocol.version)} ·
input {html.escape(str(source.get("path")))} (sha256 {html.escape(str(source.get("sha256"))[:16])}…,
{source.get("participants")} participants, {source.get("rows")} rows) · emostudy {__version__}.
Every number below is computed from that file by <code>emostudy analyze</code>; anova.json has
them unrounded.</p>
{_exclusions_html(results)}
<h2>Means per method</h2>{_table_html(wide)}
{comparison}
<h2>Figure 4 — mean ± SD per method and character</h2>
{_png_tag(tmp / "figures" / "figure4_means.png", "Figure 4")}
<h2>Figure 5 — confusion matrices (% of responses)</h2>
{_png_tag(tmp / "figures" / "figure5_confusion.png", "Figure 5")}
<h2>ANOVAs</h2>{"".join(sections)}
{glmm}
</body></html>
"""
