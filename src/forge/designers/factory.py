"""Build a designer by name, the way configs and the CLI name them."""

from __future__ import annotations

import os
from typing import Sequence

from forge.designers.base import RewardDesigner
from forge.designers.llm import LLMDesigner
from forge.designers.llm_config import ENV_BASE_URL, LLMConfig
from forge.designers.offline import MutationDesigner
from forge.designers.scripted import ScriptedDesigner
from forge.errors import ForgeError

DESIGNERS = ("auto", "llm", "mutate", "scripted")


def default_designer() -> str:
    """The designer a run uses when none is named: the LLM when an endpoint is configured in the
    environment, else the offline mutation operator."""
    return "llm" if os.environ.get(ENV_BASE_URL) else "mutate"


def make_designer(
    name: str,
    *,
    llm: LLMConfig | None = None,
    files: Sequence[str] = (),
    no_fitness: bool = False,
    trial: bool = True,
) -> RewardDesigner:
    """``llm``, ``mutate``, ``scripted`` (needs ``files``), or ``auto``: the LLM when an endpoint is
    configured (``llm.base_url`` or ``FORGE_LLM_BASE_URL``), else the offline mutation designer.

    ``no_fitness`` only matters to the LLM (the offline designer never reads fitness values except
    to order crossover parents, which it then skips).
    """
    key = (name or "auto").strip().lower()
    if key == "auto":
        key = "llm" if llm is not None and llm.base_url else default_designer()
    if key == "llm":
        config = llm if llm is not None else LLMConfig.from_env()
        if no_fitness:
            config = config.with_(no_fitness=True)
        return LLMDesigner(config)
    if key == "mutate":
        return _BlindMutation(trial=trial) if no_fitness else MutationDesigner(trial=trial)
    if key == "scripted":  # cycles through the files once they are used up (see ScriptedDesigner)
        if not files:
            raise ForgeError("the scripted designer needs reward files; pass them with --reward-file (or files=...)")
        return ScriptedDesigner(files, trial=trial)
    raise ForgeError(f"unknown designer {name!r}; choose one of {', '.join(DESIGNERS)}")


class _BlindMutation(MutationDesigner):
    """The offline designer for ``no_fitness`` runs: crossover parents are ordered by the seed, never
    by fitness, so not even the choice of the leading parent depends on fitness."""

    def crossover(self, task, parents, n, seed):  # type: ignore[override]
        from dataclasses import replace

        return super().crossover(task, [replace(p, fitness=None) for p in parents], n, seed)
