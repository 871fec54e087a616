"""The quickstart path end to end at toy size: prior made and cached once, evolution, report."""

import dataclasses
import json


from forge.quickstart import QuickstartSettings, cache_root, run_quickstart

TINY = QuickstartSettings(
    explore_steps=1200, train_steps=60, generations=2, population=2, islands=1, capacity=2, budget=300, eval_episodes=1
)


def test_quickstart_pretrains_once_then_reuses_the_cached_prior(tmp_path, monkeypatch):
    monkeypatch.setenv("FORGE_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("FORGE_LLM_BASE_URL", raising=False)
    monkeypatch.setattr("forge.quickstart.packaged_prior", lambda: None)
    first = run_quickstart(tmp_path / "run1", settings=TINY)
    assert (cache_root() / "priors").is_dir()
    assert first["designer"] == "mutate"
    assert len(first["best_fitness_per_generation"]) == 2
    report = tmp_path / "run1" / "report.html"
    assert report.is_file() and (tmp_path / "run1" / "fitness.png").is_file()
    manifest = json.loads((cache_root() / "priors" / "cheetah-quickstart-v2" / "manifest.json").read_text())
    assert manifest["env_steps"] == 1200

    calls = []
    monkeypatch.setattr("forge.prior.pretrain", lambda *a, **k: calls.append(a))
    # in this process, without a second Ray start: the executor changes no number
    second = run_quickstart(tmp_path / "run2", settings=dataclasses.replace(TINY, generations=1, executor="serial"))
    assert calls == []  # the cached prior was reused
    # same seed, same run: its one generation is the first run's first
    assert second["best_fitness_per_generation"] == first["best_fitness_per_generation"][:1]


def test_quickstart_seed_option_reaches_the_run(monkeypatch, tmp_path):
    from typer.testing import CliRunner

    from forge.cli import build_app

    seen = []

    def fake(out, settings=None, console=None):
        seen.append(settings)
        return {"best_fitness_per_generation": [0.1], "wall_time_s": 1.0, "designer": "mutate", "report": "r.html"}

    monkeypatch.setattr("forge.quickstart.run_quickstart", fake)
    res = CliRunner().invoke(build_app(), ["quickstart", "--seed", "3", "--out", str(tmp_path / "q")])
    assert res.exit_code == 0, res.output
    assert seen[0].seed == 3 and seen[0].prior_seed == 0
