"""The report pages as a reader sees them: rendered by headless Chromium, every section laid out and
every figure decoded with a non-zero size. A screenshot of each page is kept in the test's folder."""

from __future__ import annotations

from browser import render

from forge.experiment import ExperimentSpec, run_experiment
from forge.report import build_report
from forge.report.experiment_html import build_experiment_report
from forge.studies import replay

from helpers import InProcessExecutor

TINY = ("designer=synthetic", "trainer=forge.testing.synthetic:train", "generations=3", "population=3",
        "islands=2", "capacity=3", "budget=50")
EXPERIMENT_SECTIONS = {"summary", "methods", "improvement", "curves", "profile", "costs", "cells", "studies"}
EXPERIMENT_FIGURES = {"fig-final", "fig-generations", "fig-env_steps", "fig-profile"}


def test_experiment_and_run_reports_render_in_chromium(tmp_path):
    spec = ExperimentSpec(task="cheetah-run", methods=("forge-island", "r10=revolve-auto"), seeds=(0, 1, 2),
                          settings=(*TINY, "r10:budget=500"))
    run_experiment(spec, tmp_path / "E")
    replay(tmp_path / "E" / "forge-island" / "default" / "seed-0", ["forward", "skip"], [0], executor=InProcessExecutor())
    page = build_experiment_report(tmp_path / "E", reps=300)
    for name in ("final", "generations", "env_steps", "profile"):
        for fmt in ("png", "svg"):
            assert (tmp_path / "E" / "figures" / f"{name}.{fmt}").stat().st_size > 1000
    shot = tmp_path / "experiment.png"
    seen = render(page, tmp_path, screenshot=shot)
    heights = {s["id"]: s["height"] for s in seen["sections"]}
    assert EXPERIMENT_SECTIONS <= set(heights) and all(heights[s] > 20 for s in EXPERIMENT_SECTIONS), heights
    images = {i["id"]: i for i in seen["images"]}
    assert EXPERIMENT_FIGURES <= set(images)
    for ident in EXPERIMENT_FIGURES:
        assert images[ident]["width"] > 200 and images[ident]["height"] > 100 and images[ident]["shown"] > 0, images[ident]
    assert shot.stat().st_size > 10_000
    # the cell table links every cell's own run report, which renders too
    cell = tmp_path / "E" / "forge-island" / "default" / "seed-0"
    assert "forge-island/default/seed-0/report.html" in page.read_text()
    run_page = cell / "report.html"
    assert run_page.is_file()
    seen_run = render(run_page, tmp_path)
    run_heights = {s["id"]: s["height"] for s in seen_run["sections"]}
    assert {"summary", "fitness", "individuals", "lineage", "rewards", "studies"} <= set(run_heights)
    assert all(h > 10 for h in run_heights.values()), run_heights
    fig = next(i for i in seen_run["images"] if i["id"] == "fig-fitness")
    assert fig["width"] > 200 and fig["height"] > 100
    assert (cell / "fitness.svg").stat().st_size > 1000


def test_run_report_writes_svg_beside_png(finished_run):
    out = finished_run
    build_report(out.run_dir)
    assert (out.run_dir / "fitness.svg").read_text().lstrip().startswith("<?xml")
