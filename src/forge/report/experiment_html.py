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
from html import escape
from itertools import permutations
from pathlib import Path
from typing import Any, Mapping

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


def _img(images: Mapping[str, bytes], name: str, alt: str) -> str:
    data = base64.b64encode(images["png"]).decode()
    return (f"<figure><img id='fig-{name}' alt='{escape(alt)}' src='data:image/png;base64,{data}'>"
            f"<figcaption>{escape(alt)} · <a href='figures/{name}.svg'>SVG</a> · "
            f"<a href='figures/{name}.png'>PNG</a></figcaption></figure>")


def analyse(root: str | Path, reps: int = 2000, seed: int = 0) -> dict[str, Any]:
    """Every number of the report, computed from the cells on disk (deterministic bootstrap)."""
    spec, every = res.collect(root)
    results = [r for r in every if r.status == "finished"]  # a run still going would score too low
    if not results:
        raise ForgeError(f"no cell of {root} has finished yet; run or resume the experiment first")
    scores = res.final_scores(spec, results)
    estimates = stats.aggregate_estimates(scores, reps=reps, seed=seed)
    pairs = {f"{a} > {b}": stats.probability_of_improvement(scores[a], scores[b], reps=reps, seed=seed)
             for a, b in permutations(scores, 2)}
    return {"spec": spec, "results": results, "every": every, "scores": scores, "estimates": estimates,
            "improvement": pairs, "costs": res.cost_rows(spec, results)}


def build_experiment_report(root: str | Path, out: str | Path | None = None, reps: int = 2000) -> Path:
    """Write ``report.html``, ``analysis.json`` and ``figures/*.png|svg`` for an experiment; return the page."""
    store = ExperimentStore(root)
    a = analyse(root, reps=reps)
    spec, results, scores, estimates = a["spec"], a["results"], a["scores"], a["estimates"]
    html_path = Path(out) if out else store.root / "report.html"
    fig_dir = html_path.parent / "figures"

    images: dict[str, dict[str, bytes]] = {}
    so_far = res.generation_curves(spec, results, "best_so_far")
    peaks = res.generation_curves(spec, results, "best_per_generation")
    images["generations"] = figs.generation_figure(
        stats.curve_estimates(so_far, reps=max(200, reps // 4)), stats.curve_estimates(peaks, reps=max(200, reps // 4)))
    images["env_steps"] = figs.steps_figure(res.step_curves(spec, results))
    images["final"] = figs.intervals_figure(estimates)
    taus = stats.profile_thresholds(scores)
    images["profile"] = figs.profile_figure(stats.performance_profiles(scores, taus, reps=max(200, reps // 4)), taus)
    for name, data in images.items():
        write_figure(data, fig_dir / name)

    cells = spec.cells()
    done = len(results)
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>FORGE experiment · {escape(spec.task)}</title>"
             f"<style>{CSS}.ci{{color:#666;font-size:11px}}figure{{margin:1em 0}}figcaption{{font-size:12px;color:#555}}"
             "</style></head><body>"
             f"<h1>FORGE experiment: {escape(spec.task)}</h1>"]
    parts.append("<section id='summary'><h2>Summary</h2><table>")
    for k, v in (
        ("directory", str(store.root)),
        ("methods", ", ".join(spec.methods)),
        ("variants", "; ".join(f"{n}: {', '.join(s) or '(defaults)'}" for n, s in spec.variants.items())),
        ("seeds", ", ".join(map(str, spec.seeds))),
        ("settings of every cell", ", ".join(spec.settings) or "-"),
        ("prior", spec.prior or "-"),
        ("cells finished", f"{done} / {len(cells)}"),
    ):
        parts.append(f"<tr><th>{escape(k)}</th><td>{escape(str(v))}</td></tr>")
    parts.append("</table><p>Scores are each finished run's final cumulative best fitness (cells still "
                 "running or not started are listed under Cells and left out of every statistic). Intervals are 95 % "
                 "stratified-bootstrap confidence intervals (rliable); the IQM of fewer than four runs trims "
                 "nothing and equals the mean.</p></section>")

    parts.append("<section id='methods'><h2>Methods side by side</h2><table><tr><th>method</th><th>runs</th>"
                 "<th>IQM [95 % CI]</th><th>mean [95 % CI]</th><th>median [95 % CI]</th><th>per seed</th></tr>")
    for name, e in estimates.items():
        parts.append(f"<tr><td>{escape(name)}</td><td>{len(scores[name])}</td><td>{_ci(e['iqm'])}</td>"
                     f"<td>{_ci(e['mean'])}</td><td>{_ci(e['median'])}</td>"
                     f"<td>{', '.join(_f(x) for x in scores[name])}</td></tr>")
    parts.append("</table>")
    parts.append(_img(images["final"], "final", "Final best fitness per method: IQM, mean and median with 95 % CIs"))
    parts.append("</section>")

    parts.append("<section id='improvement'><h2>Probability of improvement</h2>"
                 "<p>P(X &gt; Y): the chance that a random run of X ends fitter than a random run of Y "
                 "(0.5 = no difference).</p><table><tr><th>X &gt; Y</th><th>P [95 % CI]</th></tr>")
    for name, e in a["improvement"].items():
        parts.append(f"<tr><td>{escape(name)}</td><td>{_ci(e)}</td></tr>")
    if not a["improvement"]:
        parts.append("<tr><td colspan='2'>one method only</td></tr>")
    parts.append("</table></section>")

    parts.append("<section id='curves'><h2>Learning curves</h2>")
    parts.append(_img(images["generations"], "generations", "Cumulative best fitness per generation, IQM over seeds"))
    parts.append(_img(images["env_steps"], "env_steps", "Cumulative best fitness against env steps, pretraining included"))
    parts.append("</section>")
    parts.append("<section id='profile'><h2>Performance profile</h2>")
    parts.append(_img(images["profile"], "profile", "Fraction of runs above each fitness threshold"))
    parts.append("</section>")

    parts.append("<section id='costs'><h2>Costs per run</h2><table><tr><th>method</th><th>runs</th>"
                 "<th>pretraining env steps</th><th>candidate env steps</th><th>total env steps</th>"
                 "<th>wall time</th><th>LLM tokens</th><th>failed candidates</th></tr>")
    for row in a["costs"]:
        parts.append(f"<tr><td>{escape(row['group'])}</td><td>{row['runs']}</td>"
                     f"<td>{row['pretraining_env_steps']:,.0f}</td><td>{row['candidate_env_steps']:,.0f}</td>"
                     f"<td>{row['total_env_steps']:,.0f}</td><td>{row['wall_time_s']:,.0f} s</td>"
                     f"<td>{row['llm_tokens']:,.0f}</td><td>{row['failed_candidates']:.1f}</td></tr>")
    parts.append("</table><p>Means over the runs of each method. Pretraining is counted once per run "
                 "that uses the prior, as the paper's cost table does.</p></section>")

    from forge.report.html import build_report

    for r in a["every"]:  # each cell's own page, linked from the table below
        build_report(store.cell_dir(r.cell))
    by_path = {r.cell.path: r for r in a["every"]}
    parts.append("<section id='cells'><h2>Cells</h2><table><tr><th>cell</th><th>status</th>"
                 "<th>best per generation</th><th>final</th><th>report</th></tr>")
    for cell in cells:
        r = by_path.get(cell.path)
        link = f"<a href='{escape(cell.path)}/report.html'>run report</a>" \
            if (store.cell_dir(cell) / "report.html").is_file() else "-"
        parts.append(f"<tr><td>{escape(cell.path)}</td><td>{escape(r.status if r else 'pending')}</td>"
                     f"<td>{', '.join(_f(x) for x in r.best_per_generation) if r else '-'}</td>"
                     f"<td>{_f(r.final) if r else '-'}</td><td>{link}</td></tr>")
    parts.append("</table></section>")
    studies = [dict(row, cell=r.cell.path) for r in a["every"] for row in study_rows(store.cell_dir(r.cell))]
    if studies:
        parts.append("<section id='studies'><h2>Studies on the cells</h2><p><code>forge replay</code> and "
                     "<code>forge retrain-best</code> results found in the cells' run directories.</p>")
        parts.append(studies_table(studies, "cell"))
        parts.append("</section>")
    parts.append("</body></html>")
    atomic_write_text(html_path, "\n".join(parts))
    atomic_write_json(html_path.parent / "analysis.json", {
        "scores": {k: [float(x) for x in v] for k, v in scores.items()},
        "estimates": {k: {agg: e.to_dict() for agg, e in v.items()} for k, v in estimates.items()},
        "probability_of_improvement": {k: e.to_dict() for k, e in a["improvement"].items()},
        "costs": a["costs"],
        "cells": {r.cell.path: {"status": r.status, "best_per_generation": list(r.best_per_generation),
                                "best_so_far": list(r.best_so_far), "env_steps": list(r.env_steps)} for r in a["every"]},
    })
    return html_path
