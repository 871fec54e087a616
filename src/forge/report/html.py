"""``report.html``: one self-contained page per run (the plot is embedded, no network needed).

Sections: summary and costs, the fitness plot, a table of every individual, the lineage tree as an
indented list (children under the individual whose policy they inherited), and the winning reward
sequence with unified diffs between consecutive rewards, which is how a reader sees the curriculum.
"""

from __future__ import annotations

import base64
import difflib
from html import escape
from pathlib import Path
from typing import Any

from forge.designers.base import strip_provenance
from forge.evolution.ids import parse_id
from forge.evolution.store import RunStore
from forge.io import atomic_write_text
from forge.report.plots import fitness_figure, write_figure
from forge.software import software_text

CSS = """
body{font-family:system-ui,sans-serif;margin:2em auto;max-width:1100px;color:#222}
table{border-collapse:collapse;font-size:13px}td,th{border:1px solid #ccc;padding:3px 7px;text-align:left}
th{background:#f2f2f2}tr.failed td{color:#a00}tr.win td{background:#fff7d6}
pre{background:#f7f7f7;padding:8px;overflow-x:auto;font-size:12px}
.add{color:#070}.del{color:#a00}.hunk{color:#06c}ul.tree{font-family:monospace;font-size:13px}
"""


def _f(x: Any) -> str:
    return "-" if x is None else f"{float(x):.4g}"


def tokens_text(usage: dict[str, Any]) -> str:
    """``{"total_tokens": 1200, "prompt_tokens": 1000, ...}`` as one readable line."""
    if not usage or not usage.get("total_tokens"):
        return "none (offline designer)" if not usage or not usage.get("requests") else "0"
    parts = [f"{int(usage['total_tokens']):,} in all"]
    if usage.get("prompt_tokens") is not None or usage.get("completion_tokens") is not None:
        parts[0] += f" ({int(usage.get('prompt_tokens', 0)):,} prompt, {int(usage.get('completion_tokens', 0)):,} completion)"
    if usage.get("requests"):
        parts.append(f"{int(usage['requests']):,} requests")
    if usage.get("cache_hits"):
        parts.append(f"{int(usage['cache_hits']):,} answered from the cache")
    if usage.get("latency_s"):
        parts.append(f"{float(usage['latency_s']):,.0f} s waiting for replies")
    return ", ".join(parts)


def _operator_line(row: dict[str, Any], rationale: str) -> str:
    """One line on how this reward was made: operator, reward parents, the designer's own summary."""
    operator = row.get("operator") or "?"
    parents = ", ".join(row.get("reward_parents") or [])
    summary = " ".join(rationale.split())
    if len(summary) > 300:
        summary = summary[:297] + "..."
    text = f"<b>{escape(operator)}</b>" + (f" of {escape(parents)}" if parents else "")
    return f"<p class='operator'>{text}{': ' + escape(summary) if summary else ''}</p>"


def _diff_html(a: str, b: str, name_a: str, name_b: str) -> str:
    lines = []
    for line in difflib.unified_diff(a.splitlines(), b.splitlines(), name_a, name_b, lineterm=""):
        cls = "add" if line.startswith("+") and not line.startswith("+++") else \
              "del" if line.startswith("-") and not line.startswith("---") else \
              "hunk" if line.startswith("@@") else ""
        lines.append(f'<span class="{cls}">{escape(line)}</span>' if cls else escape(line))
    return "<pre>" + ("\n".join(lines) or "(identical)") + "</pre>"


def individuals(store: RunStore) -> list[dict[str, Any]]:
    rows = []
    for ident in store.individual_ids():
        lineage = store.read_lineage(ident) if (store.ind(ident) / "lineage.json").is_file() else {}
        result = store.read_result(ident) if store.has_result(ident) else None
        ev = (result or {}).get("evaluation") or {}
        rows.append({
            "id": ident, "generation": parse_id(ident)[0], "island": lineage.get("island"),
            "operator": lineage.get("operator"), "reward_parents": lineage.get("reward_parents") or [],
            "init_from": lineage.get("init_from"),
            "fitness": None if result is None else result["fitness"],
            "error": None if result is None else result.get("error"),
            "mean_length": ev.get("mean_length"), "env_steps": None if result is None else result.get("env_steps"),
            "done": result is not None,
        })
    return rows


def lineage_tree_html(rows: list[dict[str, Any]], winners: set[str]) -> str:
    """Nested lists: roots are individuals that started from π0 / scratch; children inherited from them."""
    kids: dict[str | None, list[dict[str, Any]]] = {}
    for r in rows:
        kids.setdefault(r["init_from"], []).append(r)

    def item(r: dict[str, Any]) -> str:
        label = f"{r['id']} · {r['operator'] or '?'} · fitness {'failed' if r['error'] else _f(r['fitness'])}"
        if r["id"] in winners:
            label = f"<b>{escape(label)} ★</b>"
        else:
            label = escape(label)
        sub = kids.get(r["id"], [])
        inner = "<ul>" + "".join(item(k) for k in sub) + "</ul>" if sub else ""
        return f"<li>{label}{inner}</li>"

    return '<ul class="tree">' + "".join(item(r) for r in kids.get(None, [])) + "</ul>"


STUDIES = ("replay", "retrain-best")


def study_rows(run_root: str | Path) -> list[dict[str, Any]]:
    """One row per group of each study run on this directory (``forge replay`` / ``forge retrain-best``)."""
    from forge.io import read_json

    rows = []
    for study in STUDIES:
        path = Path(run_root) / "studies" / study / "summary.json"
        if not path.is_file():
            continue
        for group, g in read_json(path).get("groups", {}).items():
            rows.append({"study": study, "group": group, "scores": g["scores"], "iqm": g["iqm"]})
    return rows


def studies_table(rows: list[dict[str, Any]], first_column: str | None = None) -> str:
    """The studies' groups as a table; ``first_column`` names an extra leading key (the cell)."""
    head = f"<th>{first_column}</th>" if first_column else ""
    parts = [f"<table><tr>{head}<th>study</th><th>group</th><th>runs</th><th>IQM [95 % CI]</th><th>per seed</th></tr>"]
    for r in rows:
        lead = f"<td>{escape(str(r[first_column]))}</td>" if first_column else ""
        iqm = r["iqm"]
        parts.append(f"<tr>{lead}<td>{r['study']}</td><td>{escape(r['group'])}</td><td>{len(r['scores'])}</td>"
                     f"<td>{iqm['value']:.3g} [{iqm['low']:.3g}, {iqm['high']:.3g}]</td>"
                     f"<td>{', '.join(_f(x) for x in r['scores'])}</td></tr>")
    parts.append("</table>")
    return "".join(parts)


def made_with(resolved: dict[str, Any]) -> str:
    """The software that started a run and each that resumed it under other code, in a few words."""
    parts = [software_text(resolved.get("software"))]
    parts += [f"from generation {r['generation']}: {software_text(r.get('software'))}" for r in resolved.get("resumed_under", [])]
    return "; ".join(parts)


def build_report(run_dir: str | Path, out: str | Path | None = None) -> Path:
    """Write ``report.html`` and ``fitness.png``/``.svg`` into the run directory (or ``out``); return the HTML path."""
    store = RunStore(run_dir)
    config = store.read_config()
    state = store.read_state()
    gens = store.read_generations()
    rows = individuals(store)
    win = store.read_winning_lineage() or {}
    winners = set(win.get("lineage", []))
    evo = config.get("evolution", {})
    title = f"{config.get('task')} · {evo.get('method')} · seed {evo.get('seed')}"
    images = fitness_figure(gens, title)
    png = images["png"]
    html_path = Path(out) if out else store.root / "report.html"
    write_figure(images, html_path.parent / "fitness")  # PNG and SVG beside the page, for papers
    costs = state.costs
    tokens = costs.get("llm_tokens", {})

    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>FORGE · {escape(title)}</title>"
             f"<style>{CSS}</style></head><body><h1>FORGE run: {escape(title)}</h1>"]
    parts.append("<section id='summary'><table>")
    for k, v in (
        ("status", state.status),
        ("generations done", f"{state.generation} / {evo.get('generations')}"),
        ("population × islands × capacity", f"{evo.get('population')} × {evo.get('islands')} × {evo.get('capacity')}"),
        ("budget per individual", f"{evo.get('budget'):,} env steps" if evo.get("budget") else "-"),
        ("designer", config.get("designer")),
        ("best fitness", f"{_f(win.get('fitness'))} ({win.get('id', '-')})"),
        ("env steps (candidates + pretraining)",
         f"{costs.get('total_env_steps', 0):,} ({costs.get('candidate_env_steps', 0):,} + {costs.get('pretraining_env_steps', 0):,})"),
        ("wall time", f"{costs.get('wall_time_s', 0):.0f} s"),
        ("LLM tokens", tokens_text(tokens)),
        ("failed candidates", costs.get("failed_candidates", 0)),
        ("made with", made_with(config.get("resolved", {}))),
    ):
        parts.append(f"<tr><th>{escape(k)}</th><td>{escape(str(v))}</td></tr>")
    parts.append("</table></section>")
    parts.append("<section id='fitness'><h2>Fitness per generation</h2>")
    parts.append(f"<img id='fig-fitness' alt='fitness per generation' src='data:image/png;base64,{base64.b64encode(png).decode()}'>")
    if gens:
        parts.append("<table><tr><th>generation</th><th>best</th><th>mean</th><th>best so far</th>"
                     "<th>accepted</th><th>failed</th><th>migration</th></tr>")
        for g in gens:
            parts.append(f"<tr><td>{g['generation']}</td><td>{_f(g.get('best'))}</td><td>{_f(g.get('mean'))}</td>"
                         f"<td>{_f(g.get('best_so_far'))}</td><td>{g.get('accepted')}</td><td>{g.get('failed')}</td>"
                         f"<td>{'yes' if g.get('migration') else '-'}</td></tr>")
        parts.append("</table>")
    parts.append("</section>")

    parts.append("<section id='individuals'><h2>Individuals</h2><table><tr><th>id</th><th>gen</th><th>island</th><th>operator</th>"
                 "<th>fitness</th><th>mean episode length</th><th>reward parents</th><th>policy from</th>"
                 "<th>env steps</th><th>error</th></tr>")
    for r in rows:
        cls = "failed" if r["error"] else ("win" if r["id"] in winners else "")
        err = (r["error"] or "").splitlines()[0][:160] if r["error"] else ""
        parts.append(
            f"<tr class='{cls}'><td>{r['id']}</td><td>{r['generation']}</td><td>{r['island']}</td>"
            f"<td>{escape(str(r['operator']))}</td><td>{'failed' if r['error'] else _f(r['fitness'])}</td>"
            f"<td>{_f(r['mean_length'])}</td><td>{escape(', '.join(r['reward_parents']) or '-')}</td>"
            f"<td>{escape(r['init_from'] or 'π0 / scratch')}</td><td>{r['env_steps'] if r['env_steps'] is not None else '-'}</td>"
            f"<td>{escape(err) if r['done'] else 'not finished'}</td></tr>")
    parts.append("</table></section>")

    parts.append("<section id='lineage'><h2>Lineage tree</h2><p>Each individual is listed under the one whose policy it inherited; "
                 "★ marks the winning lineage.</p>")
    parts.append(lineage_tree_html(rows, winners))
    parts.append("</section>")

    parts.append("<section id='rewards'><h2>Winning reward sequence</h2>")
    seq = win.get("lineage", [])
    if not seq:
        parts.append("<p>No successful individual yet.</p>")
    prev: tuple[str, str] | None = None
    for n, ident in enumerate(seq):
        src = store.reward_source(ident)
        row = next((r for r in rows if r["id"] == ident), {})
        parts.append(f"<h3>{n}. {ident} (fitness {_f(row.get('fitness'))})</h3>")
        parts.append(_operator_line(row, store.rationale(ident)))
        if prev is None:
            parts.append(f"<pre>{escape(src)}</pre>")
        else:
            # the "# forge ..." provenance lines differ between any two children: the line above says it
            parts.append(_diff_html(strip_provenance(prev[1]), strip_provenance(src), prev[0], ident))
            parts.append(f"<details><summary>full source</summary><pre>{escape(src)}</pre></details>")
        prev = (ident, src)
    parts.append("</section>")
    studies = study_rows(store.root)
    if studies:
        parts.append("<section id='studies'><h2>Studies</h2><p>Final fitness of each group of "
                     "<code>forge replay</code> / <code>forge retrain-best</code> on this run "
                     "(RUN/studies/*/summary.json).</p>")
        parts.append(studies_table(studies))
        parts.append("</section>")
    parts.append("</body></html>")
    atomic_write_text(html_path, "\n".join(parts))
    return html_path
