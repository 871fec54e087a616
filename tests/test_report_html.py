"""The run report: plot series, HTML sections, the lineage tree and the winning diffs."""

from __future__ import annotations

import re
from html import escape as html_escape

from typer.testing import CliRunner

from forge.evolution.store import RunStore
from forge.testing.synthetic import SyntheticDesigner
from forge.report import build_report, fitness_series

from helpers import make_run


def test_fitness_series_skips_failed_generations_and_carries_best():
    gens = [
        {"generation": 0, "best": 1.0, "mean": 0.5},
        {"generation": 1, "best": None, "mean": None},  # everything failed
        {"generation": 2, "best": 0.8, "mean": 0.7},
        {"generation": 3, "best": 2.0, "mean": 1.1},
    ]
    s = fitness_series(gens)
    assert s["best_so_far"] == [1.0, 1.0, 1.0, 2.0]
    assert s["best"] == [1.0, None, 0.8, 2.0]


def test_report_has_plot_table_tree_and_diffs(finished_run):
    out = finished_run
    path = build_report(out.run_dir)
    html = path.read_text()
    assert (out.run_dir / "fitness.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "data:image/png;base64," in html
    store = RunStore(out.run_dir)
    for ident in store.individual_ids():
        assert f"<td>{ident}</td>" in html
    # the winning lineage is nested: each member appears inside its predecessor's list item
    chain = out.winning_lineage
    assert len(chain) >= 2
    tree = html.split("<h2>Lineage tree</h2>")[1].split("<h2>")[0]
    positions = [tree.index(f"{i} ·") for i in chain]
    assert positions == sorted(positions)
    for a, b in zip(chain, chain[1:]):
        between = tree[tree.index(f"{a} ·"):tree.index(f"{b} ·")]
        assert between.count("<ul>") >= 1
    # the winning reward sequence with unified diffs between consecutive rewards
    seq = html.split("<h2>Winning reward sequence</h2>")[1]
    assert seq.count("<h3>") == len(chain)
    assert seq.count("<p class='operator'>") == len(chain)  # how each reward was made, above its diff
    assert re.search(r"<p class='operator'><b>(mutation|crossover)</b> of g\d\d-c\d\d[^<]*: (mutation|crossover): W=", seq)
    assert re.search(r'<span class="del">-\s+W = ', seq) and re.search(r'<span class="add">\+\s+W = ', seq)
    assert f"{out.best_fitness:.4g}" in html
    from forge.software import software, software_text

    assert f"<tr><th>made with</th><td>{html_escape(software_text(software()))}</td></tr>" in html


def test_report_on_run_with_failures_and_cli(tmp_path):
    out = make_run(tmp_path, SyntheticDesigner(fail="mutations"))
    from forge.cli import build_app

    res = CliRunner().invoke(build_app(), ["report", str(out.run_dir)])
    assert res.exit_code == 0, res.output
    html = (out.run_dir / "report.html").read_text()
    assert html.count("<tr class='failed'>") == 10
    res = CliRunner().invoke(build_app(), ["report", str(tmp_path / "missing")])
    assert res.exit_code == 2 and "not a FORGE run directory" in res.output


def test_llm_usage_reads_as_a_sentence():
    from forge.report.html import tokens_text

    assert tokens_text({}) == "none (offline designer)"
    assert tokens_text({"total_tokens": 0, "requests": 0}) == "none (offline designer)"
    line = tokens_text({"total_tokens": 12345, "prompt_tokens": 10000, "completion_tokens": 2345, "requests": 8,
                        "cache_hits": 2, "latency_s": 61.2})
    assert line == "12,345 in all (10,000 prompt, 2,345 completion), 8 requests, 2 answered from the cache, 61 s waiting for replies"


def test_reward_diffs_leave_out_the_provenance_lines():
    from forge.report.html import _diff_html
    from forge.designers.base import provenance_header, strip_provenance

    parent = provenance_header("forge mutation: rescaled w from 1 to 2") + "w = 2.0\nx = 1\n"
    child = provenance_header("forge mutation: rescaled w from 2 to 3") + "w = 3.0\nx = 1\n"
    diff = _diff_html(strip_provenance(parent), strip_provenance(child), "a", "b")
    assert "forge mutation" not in diff and "-w = 2.0" in diff and "+w = 3.0" in diff
