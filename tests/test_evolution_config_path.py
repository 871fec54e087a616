"""One configuration path: every door into a run (``forge evolve``, the quickstart, experiments,
Python) builds its RunConfig with ``build_run_config``, so equal settings give equal runs; and an LLM
designer keeps a generation's requests in flight at once while finished proposals already train."""

from __future__ import annotations


import pytest
from typer.testing import CliRunner

from forge.cli import build_app
from forge.errors import ConfigError
from forge.evolution import build_run_config
from forge.evolution.loop import run_evolution
from forge.testing.synthetic import TRAINER
from forge.quickstart import QuickstartSettings, quickstart_config

from forge.designers.loopback import LoopbackChatServer
from helpers import FailsAfter, StreamingRecorder
from test_import_order import module_imports


def test_nothing_outside_the_command_line_imports_a_commands_module():
    offenders = sorted(f"{m} -> {t}" for m, ts in module_imports().items() if not m.endswith(".commands")
                       and m != "forge.cli" and not m.startswith("forge.cli.")
                       for t in ts if t.endswith(".commands"))
    assert not offenders, offenders


def cli_config(monkeypatch, args: list[str]):
    """The RunConfig ``forge evolve ARGS`` would run (the loop is replaced by a recorder)."""
    seen = []
    monkeypatch.setattr("forge.evolution.loop.run_evolution", lambda cfg, run_dir, **k: seen.append(cfg))
    res = CliRunner().invoke(build_app(), ["evolve", *args])
    assert res.exit_code == 0, res.output
    return seen[0]


@pytest.mark.parametrize("llm", [False, True])
def test_quickstart_python_and_cli_build_equal_configs(monkeypatch, tmp_path, llm):
    if llm:
        monkeypatch.setenv("FORGE_LLM_BASE_URL", "http://127.0.0.1:9/v1")
    else:
        monkeypatch.delenv("FORGE_LLM_BASE_URL", raising=False)
    monkeypatch.chdir(tmp_path)
    s = QuickstartSettings()
    prior = tmp_path / "prior"
    quick = quickstart_config(s, prior)
    python = build_run_config(task=s.task, prior="prior", method="forge-island", generations=s.generations,
                              population=s.population, islands=s.islands, capacity=s.capacity, budget=s.budget,
                              seed=s.seed, executor="ray", overrides=[f"adapt.eval_episodes={s.eval_episodes}"])
    cli = cli_config(monkeypatch, [
        "--task", s.task, "--prior", "prior", "--method", "forge-island", "--generations", str(s.generations),
        "--population", str(s.population), "--islands", str(s.islands), "--capacity", str(s.capacity),
        "--budget", str(s.budget), "--seed", str(s.seed), "--executor", "ray",
        "--set", f"adapt.eval_episodes={s.eval_episodes}", "--out", str(tmp_path / "run")])
    assert quick.to_dict() == python.to_dict() == cli.to_dict()
    assert quick.designer == ("llm" if llm else "mutate")
    assert quick.proposals_in_flight() == (s.population if llm else 1)


def test_in_flight_follows_the_population_and_its_caps(monkeypatch):
    monkeypatch.delenv("FORGE_LLM_MAX_IN_FLIGHT", raising=False)
    def in_flight(*settings: str) -> int:
        cfg = build_run_config(task="cheetah-run", designer="llm", population=6, overrides=["trainer=" + TRAINER, *settings])
        return cfg.proposals_in_flight()

    assert in_flight() == 6
    assert in_flight("llm.max_in_flight=2") == 2
    assert in_flight("propose_workers=3") == 3
    monkeypatch.setenv("FORGE_LLM_MAX_IN_FLIGHT", "5")
    assert in_flight() == 5
    monkeypatch.setenv("FORGE_LLM_MAX_IN_FLIGHT", "many")
    with pytest.raises(ConfigError, match="FORGE_LLM_MAX_IN_FLIGHT"):
        in_flight()
    assert build_run_config(task="cheetah-run", designer="synthetic", population=6,
                            overrides=["trainer=" + TRAINER]).proposals_in_flight() == 1


def test_contradicting_options_are_refused(tmp_path):
    reward = tmp_path / "r.py"
    reward.write_text("x")
    with pytest.raises(ConfigError, match="scripted designer"):
        build_run_config(task="cheetah-run", designer="mutate", reward_files=[reward], overrides=["trainer=" + TRAINER])
    with pytest.raises(ConfigError, match="serial executor"):
        build_run_config(task="cheetah-run", designer="synthetic", executor="serial", ray_address="127.0.0.1:1",
                         overrides=["trainer=" + TRAINER])
    scripted = build_run_config(task="cheetah-run", reward_files=[reward], overrides=["trainer=" + TRAINER])
    assert scripted.designer == "scripted" and scripted.reward_files == (str(reward.resolve()),)
    ray = build_run_config(task="cheetah-run", designer="synthetic", ray_address="127.0.0.1:1",
                           overrides=["trainer=" + TRAINER])
    assert ray.executor.kind == "ray"


def llm_run_config(server: LoopbackChatServer, population: int = 4):
    return build_run_config(
        task="cheetah-run", designer="llm", generations=2, population=population, islands=2, budget=10, seed=3,
        overrides=["trainer=" + TRAINER, *(f"llm.{k}={v}" for k, v in server.llm_settings().items())])


def test_an_llm_generation_has_every_request_in_flight_and_trains_each_answer_at_once(tmp_path, monkeypatch):
    monkeypatch.delenv("FORGE_LLM_MAX_IN_FLIGHT", raising=False)
    # generation 0's four initial requests are answered at once; in generation 1 the first request
    # is answered at once and the other three after a second
    server = LoopbackChatServer(delay=lambda n: 1.0 if n > 5 else 0.3)
    try:
        recorder = StreamingRecorder()
        out = run_evolution(llm_run_config(server), tmp_path / "run", executor=recorder)
    finally:
        server.close()
    assert out.generations_done == 2 and server.chats == 8
    assert server.max_in_flight == 4  # a generation's requests went out together, not one by one
    first_child_of_g1 = min(t for ident, t in recorder.starts.items() if ident.startswith("g01"))
    assert first_child_of_g1 < server.reply_times[-1] - 0.5  # it trained while the others were still asked


def test_a_designer_failure_after_some_answers_keeps_the_children_already_answered(tmp_path):
    """An endpoint that goes away mid-generation stops the run with the LLM's error, but the children
    whose rewards came back first have trained and are stored for the resume."""
    server = LoopbackChatServer(delay=lambda n: 0.0)
    cfg = llm_run_config(server, population=3)
    run_dir = tmp_path / "run"

    from forge.evolution.assembly import build_designer
    from forge.evolution.store import RunStore

    store = RunStore(run_dir)
    try:
        with pytest.raises(ConfigError, match="went away"):
            # the first mutation is answered; the second fails half a second later, after it was queued
            goes_away = FailsAfter(build_designer(cfg, store), 1, ConfigError("the LLM endpoint went away"), delay=0.5)
            run_evolution(cfg, run_dir, designer=goes_away, executor=StreamingRecorder())
    finally:
        server.close()
    trained_g1 = [i for i in store.individual_ids() if i.startswith("g01") and store.has_result(i)]
    assert len(trained_g1) == 1


def test_exponent_notation_is_a_number_in_set_and_in_config_files(tmp_path):
    """YAML 1.1 reads 1e-4 as a string; FORGE reads it as the number the docs' examples mean."""
    cfg = build_run_config(task="cheetah-run", designer="synthetic",
                           overrides=["trainer=" + TRAINER, "adapt.lr=1e-4", "adapt.ridge=1E-6"])
    assert cfg.adapt.lr == 1e-4 and cfg.adapt.ridge == 1e-6
    path = tmp_path / "run.yaml"
    path.write_text("task: cheetah-run\ndesigner: synthetic\ntrainer: " + TRAINER + "\nadapt: {lr: 3e-4}\n")
    assert build_run_config(task=None, config_file=path).adapt.lr == 3e-4
    with pytest.raises(ConfigError, match="adapt.lr must be a number, got 'fast'"):
        build_run_config(task="cheetah-run", designer="synthetic", overrides=["trainer=" + TRAINER, "adapt.lr=fast"])
