"""``EXP/report.html``: one self-contained page for a whole experiment, and its numbers as JSON.

Sections (each an element with a stable id, which the browser test checks): ``summary`` (the grid),
``methods`` (IQM / mean / median with 95 % CIs and every seed's score), ``improvement`` (probability
of improvement between every pair of methods), ``curves`` (fitness per generation and against env
steps), ``profile`` (performance profile), ``costs`` (env steps with pretraining, wall time, LLM
tokens per run: the paper's cost table) and ``cells`` (every run, linked to its own report).

Every figure is also written as PNG and SVG under ``EXP/figures/``; ``EXP/analysis.json`` holds the
numbers the page shows.
"""

from __future__ import annotations

import base64
import os
from html import escape
from itertools import permutations
from pathlib import Path
from typing import Any, Mapping, Sequence

from forge.errors import ForgeError
from forge.experiment import results as res
from forge.experiment import stats
from forge.experiment.store import ExperimentStore
from forge.io import atomic_write_json, atomic_write_text
from forge.report import experiment_figures as figs
from forge.report.html import CSS, _f, studies_table, study_rows
from forge.report.plots import write_figure


def _ci(e: stats.Estimate) -> str:
    return f"{e.value:.3g} <span class='ci'>[{e.low:.3g}, {e.high:.3g}]</span>"


def _img(images: Mapping[str, bytes], name: str, alt: str, folder: str = "figures") -> str:
    data = base64.b64encode(images["png"]).decode()
    return (f"<figure><img id='fig-{name}' alt='{escape(alt)}' src='data:image/png;base64,{data}'>"
            f"<figcaption>{escape(alt)} · <a href='{escape(folder)}/{name}.svg'>SVG</a> · "
            f"<a href='{escape(folder)}/{name}.png'>PNG</a></figcaption></figure>")


def analyse(roots: str | Path | Sequence[str | Path], reps: int = 2000, seed: int = 0) -> dict[str, Any]:
    """Every number of the report, computed from the cells on disk (deterministic bootstrap).

    ``roots`` is one experiment directory or several of one task, pooled (see ``results.collect_many``)."""
    roots = [roots] if isinstance(roots, (str, Path)) else list(roots)
    specs, every = res.collect_many(roots)
    results = [r for r in every if r.status == "finished"]  # a run still going would score too low
    if not results:
        where = ", ".join(str(r) for r in roots)
        raise ForgeError(f"no cell of {where} has finished yet; run or resume the experiment first")
    scores = res.final_scores(results)
    estimates = stats.aggregate_estimates(scores, reps=reps, seed=seed)
    pairs = {f"{a} > {b}": stats.probability_of_improvement(scores[a], scores[b], reps=reps, seed=seed)
             for a, b in permutations(scores, 2)}
    return {"specs": specs, "results": results, "every": every, "scores": scores, "estimates": estimates,
            "improvement": pairs, "costs": res.cost_rows(results)}


def asset_paths(page: Path) -> tuple[Path, Path]:
    """Where a page's figures and numbers go: ``figures/`` and ``analysis.json`` beside ``report.html``;
    ``NAME-figures/`` and ``NAME-analysis.json`` beside any other ``NAME.html``, so a pooled page
    written into one of its experiments never overwrites that experiment's own report files."""
    if page.name == "report.html":
        return page.parent / "figures", page.parent / "analysis.json"
    return page.parent / f"{page.stem}-figures", page.parent / f"{page.stem}-analysis.json"


def build_experiment_report(
    roots: str | Path | Sequence[str | Path], out: str | Path | None = None, reps: int = 2000
) -> Path:
    """Write ``report.html``, ``analysis.json`` and ``figures/*.png|svg`` for an experiment; return the page.

    Several experiment directories (of one task) make one page over all their cells; it needs ``out``."""
    roots = [roots] if isinstance(roots, (str, Path)) else list(roots)
    if len(roots) > 1 and out is None:
        raise ForgeError("a report over several experiments needs --out PAGE.html (it belongs to none of them)")
    a = analyse(roots, reps=reps)
    html_path = Path(out) if out else ExperimentStore(roots[0]).root / "report.html"
    fig_dir, json_path = asset_paths(html_path)
    images = _figures(a, reps)
    for name, data in images.items():
        write_figure(data, fig_dir / name)

    from forge.report.html import build_report

    for r in a["every"]:  # each cell's own page, linked from the cells table
        build_report(r.run_dir)
    specs = a["specs"]
    cells = [(root, cell) for root, spec in specs for cell in spec.cells()]
    several = len(specs) > 1
    parts = [
        *_head(specs[0][1].task),
        *_summary_section(specs, len(a["results"]), len(cells)),
        *_methods_section(a["estimates"], a["scores"], images, fig_dir.name),
        *_improvement_section(a["improvement"]),
        *_curves_sections(images, fig_dir.name),
        *_costs_section(a["costs"]),
        *_cells_section(cells, a["every"], html_path, several),
        *_studies_section(a["every"]),
        "</body></html>",
    ]
    atomic_write_text(html_path, "\n".join(parts))
    atomic_write_json(json_path, _analysis_json(a, several))
    return html_path


def _figures(a: Mapping[str, Any], reps: int) -> dict[str, dict[str, bytes]]:
    """The page's four figures, each as PNG and SVG bytes."""
    results, scores = a["results"], a["scores"]
    so_far = res.generation_curves(results, "best_so_far")
    peaks = res.generation_curves(results, "best_per_generation")
    taus = stats.profile_thresholds(scores)
    return {
        "generations": figs.generation_figure(stats.curve_estimates(so_far, reps=max(200, reps // 4)),
                                              stats.curve_estimates(peaks, reps=max(200, reps // 4))),
        "env_steps": figs.steps_figure(res.step_curves(results)),
        "final": figs.intervals_figure(a["estimates"]),
        "profile": figs.profile_figure(stats.performance_profiles(scores, taus, reps=max(200, reps // 4)), taus),
    }


def _head(task: str) -> list[str]:
    return [f"<!doctype html><html><head><meta charset='utf-8'><title>FORGE experiment · {escape(task)}</title>"
            f"<style>{CSS}.ci{{color:#666;font-size:11px}}figure{{margin:1em 0}}figcaption{{font-size:12px;color:#555}}"
            "</style></head><body>"
            f"<h1>FORGE experiment: {escape(task)}</h1>"]


def _summary_section(specs: Sequence[tuple[Path, Any]], finished: int, total: int) -> list[str]:
    parts = ["<section id='summary'><h2>Summary</h2>"]
    if len(specs) > 1:
        parts.append(f"<p>{len(specs)} experiments of one task with their cells pooled: a method's runs from "
                     "several of them count as one method (checked to be configured alike apart from the "
                     "seed).</p>")
    for root, spec in specs:
        parts.append("<table>")
        for k, v in (
            ("directory", str(root)),
            ("methods", ", ".join(spec.methods)),
            ("variants", "; ".join(f"{n}: {', '.join(s) or '(defaults)'}" for n, s in spec.variants.items())),
            ("seeds", ", ".join(map(str, spec.seeds))),
            ("settings of every cell", ", ".join(spec.settings) or "-"),
            ("prior", spec.prior or "-"),
        ):
            parts.append(f"<tr><th>{escape(k)}</th><td>{escape(str(v))}</td></tr>")
        parts.append("</table>")
    parts.append(f"<p>Cells finished: {finished} / {total}. ")
    parts.append("Scores are each finished run's final cumulative best fitness (cells still "
                 "running or not started are listed under Cells and left out of every statistic). Intervals are 95 % "
                 "stratified-bootstrap confidence intervals (rliable); the IQM of fewer than four runs trims "
                 "nothing and equals the mean.</p></section>")
    return parts


def _methods_section(estimates: Mapping[str, Any], scores: Mapping[str, Any], images: Mapping[str, Any],
                     fig_folder: str) -> list[str]:
    parts = ["<section id='methods'><h2>Methods side by side</h2><table><tr><th>method</th><th>runs</th>"
             "<th>IQM [95 % CI]</th><th>mean [95 % CI]</th><th>median [95 % CI]</th><th>per seed</th></tr>"]
    for name, e in estimates.items():
        parts.append(f"<tr><td>{escape(name)}</td><td>{len(scores[name])}</td><td>{_ci(e['iqm'])}</td>"
                     f"<td>{_ci(e['mean'])}</td><td>{_ci(e['median'])}</td>"
                     f"<td>{', '.join(_f(x) for x in scores[name])}</td></tr>")
    parts.append("</table>")
    parts.append(_img(images["final"], "final", "Final best fitness per method: IQM, mean and median with 95 % CIs", fig_folder))
    parts.append("</section>")
    return parts


def _improvement_section(improvement: Mapping[str, Any]) -> list[str]:
    parts = ["<section id='improvement'><h2>Probability of improvement</h2>"
             "<p>P(X &gt; Y): the chance that a random run of X ends fitter than a random run of Y "
             "(0.5 = no difference).</p><table><tr><th>X &gt; Y</th><th>P [95 % CI]</th></tr>"]
    for name, e in improvement.items():
        parts.append(f"<tr><td>{escape(name)}</td><td>{_ci(e)}</td></tr>")
    if not improvement:
        parts.append("<tr><td colspan='2'>one method only</td></tr>")
    parts.append("</table></section>")
    return parts


def _curves_sections(images: Mapping[str, Any], fig_folder: str) -> list[str]:
    return [
        "<section id='curves'><h2>Learning curves</h2>",
        _img(images["generations"], "generations", "Cumulative best fitness per generation, IQM over seeds", fig_folder),
        _img(images["env_steps"], "env_steps", "Cumulative best fitness against env steps, pretraining included", fig_folder),
        "</section>",
        "<section id='profile'><h2>Performance profile</h2>",
        _img(images["profile"], "profile", "Fraction of runs above each fitness threshold", fig_folder),
        "</section>",
    ]


def _costs_section(costs: Sequence[Mapping[str, Any]]) -> list[str]:
    parts = ["<section id='costs'><h2>Costs per run</h2><table><tr><th>method</th><th>runs</th>"
             "<th>pretraining env steps</th><th>candidate env steps</th><th>total env steps</th>"
             "<th>wall time</th><th>LLM tokens</th><th>failed candidates</th></tr>"]
    for row in costs:
        parts.append(f"<tr><td>{escape(row['group'])}</td><td>{row['runs']}</td>"
                     f"<td>{row['pretraining_env_steps']:,.0f}</td><td>{row['candidate_env_steps']:,.0f}</td>"
                     f"<td>{row['total_env_steps']:,.0f}</td><td>{row['wall_time_s']:,.0f} s</td>"
                     f"<td>{row['llm_tokens']:,.0f}</td><td>{row['failed_candidates']:.1f}</td></tr>")
    parts.append("</table><p>Means over the runs of each method. Pretraining is counted once per run "
                 "that uses the prior, as the paper's cost table does.</p></section>")
    return parts


def _cells_section(cells: Sequence[tuple[Path, Any]], every: Sequence[Any], html_path: Path, several: bool) -> list[str]:
    by_dir = {r.run_dir: r for r in every}
    parts = ["<section id='cells'><h2>Cells</h2><table><tr>" + ("<th>experiment</th>" if several else "")
             + "<th>cell</th><th>status</th><th>best per generation</th><th>final</th><th>report</th></tr>"]
    for root, cell in cells:
        run_dir = root / cell.path
        r = by_dir.get(run_dir)
        page = run_dir / "report.html"
        href = Path(os.path.relpath(page, html_path.parent)).as_posix()
        link = f"<a href='{escape(href)}'>run report</a>" if page.is_file() else "-"
        parts.append("<tr>" + (f"<td>{escape(root.name)}</td>" if several else "")
                     + f"<td>{escape(cell.path)}</td><td>{escape(r.status if r else 'pending')}</td>"
                     f"<td>{', '.join(_f(x) for x in r.best_per_generation) if r else '-'}</td>"
                     f"<td>{_f(r.final) if r else '-'}</td><td>{link}</td></tr>")
    parts.append("</table></section>")
    return parts


def _studies_section(every: Sequence[Any]) -> list[str]:
    studies = [dict(row, cell=r.cell.path) for r in every for row in study_rows(r.run_dir)]
    if not studies:
        return []
    return ["<section id='studies'><h2>Studies on the cells</h2><p><code>forge replay</code> and "
            "<code>forge retrain-best</code> results found in the cells' run directories.</p>",
            studies_table(studies, "cell"), "</section>"]


def _analysis_json(a: Mapping[str, Any], several: bool) -> dict[str, Any]:
    """``analysis.json``: the page's numbers for scripts."""
    return {
        "scores": {k: [float(x) for x in v] for k, v in a["scores"].items()},
        "estimates": {k: {agg: e.to_dict() for agg, e in v.items()} for k, v in a["estimates"].items()},
        "probability_of_improvement": {k: e.to_dict() for k, e in a["improvement"].items()},
        "costs": a["costs"],
        "experiments": [str(root) for root, _ in a["specs"]],
        "cells": {(f"{r.experiment.name}/{r.cell.path}" if several else r.cell.path): {
            "status": r.status, "best_per_generation": list(r.best_per_generation),
            "best_so_far": list(r.best_so_far), "env_steps": list(r.env_steps)} for r in a["every"]},
    }
