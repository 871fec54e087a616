"""Reward-policy co-evolution: the island database, the methods, the generation loop and the run store.

Public surface::

    from forge.evolution import build_run_config, run_evolution, resume_run
    config = build_run_config(task="cheetah-run", prior="priors/cheetah", generations=3)
    outcome = run_evolution(config, "runs/demo")

``build_run_config`` decides what ``forge evolve`` decides from the same settings (the default
designer, a Ray address meaning the Ray executor); a ``RunConfig`` made directly takes its field
defaults as they are.
"""

from forge.evolution.config import EvolutionConfig, ExecutorConfig, RunConfig
from forge.evolution.settings import build_run_config, resolve_config
from forge.evolution.database import Database, Member
from forge.evolution.loop import Evolution, LoopObserver, RunInterrupted, RunOutcome, run_evolution
from forge.evolution.planning import ChildPlan, plan_generation, select
from forge.evolution.methods import METHODS, Method, get_method
from forge.evolution.resume import load_run_config, resume_run
from forge.evolution.store import RunStore

__all__ = [
    "METHODS",
    "ChildPlan",
    "Database",
    "Evolution",
    "EvolutionConfig",
    "ExecutorConfig",
    "LoopObserver",
    "Member",
    "Method",
    "RunConfig",
    "RunInterrupted",
    "RunOutcome",
    "RunStore",
    "build_run_config",
    "get_method",
    "load_run_config",
    "plan_generation",
    "resolve_config",
    "resume_run",
    "run_evolution",
    "select",
]
