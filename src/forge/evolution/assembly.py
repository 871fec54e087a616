"""Building a run's parts from its config: the designer, the learner settings, the executor.

Also what a run directory records about its config (:func:`resolved_config_dict`) and what must
match for a directory to be continued (:func:`comparable_config`). The heavy packages (torch for
the learner, the LLM client, Ray) are imported inside the functions that need them, so reading a
config or planning a generation never pays for them.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Mapping

from forge.designers.base import RewardDesigner
from forge.errors import ConfigError
from forge.evolution.config import ExecutorConfig, RunConfig
from forge.evolution.planning import island_capacity, n_islands
from forge.evolution.store import RunStore
from forge.execution.base import Executor
from forge.io import read_json
from forge.software import software, software_changes


def build_designer(config: RunConfig, store: RunStore) -> RewardDesigner:
    """The configured designer; the LLM one caches its responses in ``RUN/llm_cache`` and, unless the run
    or the environment caps it, works on all of a generation's initial rewards at once."""
    no_fitness = not config.method.show_fitness
    if config.designer == "synthetic":
        from forge.testing.synthetic import SyntheticDesigner

        return SyntheticDesigner(no_fitness=no_fitness)  # type: ignore[return-value]
    from forge.designers import make_designer

    llm = None
    if config.designer == "llm":
        llm = config.llm_config(cache_dir=str(store.llm_cache_dir), max_in_flight=config.proposals_in_flight())
    return make_designer(config.designer, llm=llm, files=list(config.reward_files), no_fitness=no_fitness)


def build_executor(config: RunConfig, trainer: Any = None, *, budget: int | None = None,
                   uses_prior: bool | None = None) -> Executor:
    """The run's executor; ``budget`` (the longest job, for the timeout) and ``uses_prior`` default to the
    run's own, and are set by studies that train other budgets or learners over a run."""
    uses_prior = config.method.uses_prior if uses_prior is None else uses_prior
    return executor_from(config.executor, trainer=trainer or config.trainer,
                         prior_dir=config.prior if uses_prior else None, budget=budget or config.evolution.budget)


def executor_from(exe: ExecutorConfig, *, trainer: Any = None, prior_dir: str | None, budget: int) -> Executor:
    """An executor with ``exe``'s settings for jobs of at most ``budget`` env steps (their time limit)."""
    from forge.execution import DEFAULT_TRAINER, make_executor

    return make_executor(
        exe.kind, trainer=trainer or DEFAULT_TRAINER, prior_dir=prior_dir,
        timeout_s=exe.timeout_for(budget), torch_threads=exe.torch_threads, device=exe.device,
        ray_address=exe.ray_address, cpus_per_candidate=exe.cpus_per_candidate,
        gpus_per_candidate=exe.gpus_per_candidate, fresh_process=exe.fresh_process,
        infra_retries=exe.infra_retries, py_modules=exe.py_modules,
    )


def pretraining_env_steps(prior_dir: str | None) -> int:
    """Env steps the prior cost (its manifest's ``pretraining_env_steps``: exploration plus any expert
    episodes), so a run's totals include pretraining. 0 without a prior."""
    if not prior_dir:
        return 0
    path = Path(prior_dir) / "manifest.json"
    if not path.is_file():
        return 0
    from forge.prior.artifact import manifest_env_steps

    try:
        manifest = read_json(path)
    except (OSError, ValueError):
        return 0
    return manifest_env_steps(manifest)


def _without_secrets(llm: Mapping[str, Any] | None) -> dict[str, Any]:
    """A run's llm settings without the API key, which comes from the environment and is never stored."""
    return {k: v for k, v in dict(llm or {}).items() if k != "api_key"}


def software_on_resume(stored: Mapping[str, Any], now: Mapping[str, Any], generation: int
                       ) -> tuple[list[str], dict[str, Any] | None]:
    """What changed since the software that last ran a stored run (``resolved.software`` when it started,
    the last of ``resolved.resumed_under`` since), and the config to store with ``now`` added as the
    software that runs it from ``generation`` on (None when nothing changed). So a run resumed under
    new code warns once, and its record lists every software that trained some of its children."""
    resolved = stored.get("resolved", {})
    resumes = list(resolved.get("resumed_under", []))
    last = resumes[-1]["software"] if resumes else resolved.get("software")
    changes = software_changes(last, now)
    if not changes:
        return [], None
    updated = dict(stored, resolved=dict(resolved, resumed_under=resumes + [{"generation": int(generation),
                                                                               "software": dict(now)}]))
    return changes, updated


def comparable_config(d: Mapping[str, Any]) -> dict[str, Any]:
    """What must match for a directory to be continued with a config: all but where candidates run.

    ``d`` is normalised through :class:`RunConfig` first, so a directory written when ``adapt`` and
    ``llm`` were stored as bare overrides compares equal to the same run's resolved config. A stored
    configuration that no longer validates says why, as ``forge resume`` would."""
    try:
        d = RunConfig.from_dict({k: v for k, v in d.items() if k != "resolved"}).to_dict()
    except ConfigError as exc:
        raise ConfigError(f"the run directory's configuration is not valid: {exc}") from None
    out = {k: v for k, v in d.items() if k not in ("resolved", "executor", "propose_workers")}
    out["llm"] = _without_secrets(out.get("llm"))
    return out


def resolved_config_dict(config: RunConfig) -> dict[str, Any]:
    """The config as stored: everything resolved, minus secrets (an API key comes from the environment)."""
    d = config.to_dict()
    d["llm"] = _without_secrets(d.get("llm"))
    m = config.method
    d["resolved"] = {  # what the run derives from its settings (``adapt`` above is already resolved)
        "method": dataclasses.asdict(m),
        "islands": n_islands(config.evolution, m),
        "island_capacity": island_capacity(config.evolution, m),
        "candidate_timeout_s": config.executor.timeout_for(config.evolution.budget),
        "software": software(),  # what started the run; a resume under other software says so
    }
    return d
