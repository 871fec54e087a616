"""The run directory (docs/architecture.md, "The run-directory contract"). Only the driver writes it, and every write is atomic.

Layout::

    RUN/
      config.json, config.yaml      fully resolved configuration (plus the resolved learner config)
      state.json                    generation in progress, its plans, the database, finished ids, costs
      generations.json              one summary per finished generation (the report reads it)
      winning_lineage.json          π*'s id, fitness and the ordered reward sequence that trained it
      winning_lineage/NN_<id>.py    that reward sequence as files, oldest first
      llm_cache/                    the LLM designer's response cache (a resumed run re-asks nothing)
      individuals/<id>/             one folder per individual (id = gGG-cCC):
        reward.py  prompt.json  response.txt  rationale.txt  proposal.json
        lineage.json                reward parents, policy parent and the checkpoint it started from
        checkpoint/                 model.safetensors + checkpoint.json (absent when it failed)
        metrics.json  component_stats.json
        result.json                 fitness, evaluation, error, env steps, wall time

A file appears complete or not at all, so after a SIGKILL the presence of ``result.json`` means the
individual finished and ``proposal.json`` means its designer call was answered.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable, Mapping

from forge.adapt.candidate import CandidateResult
from forge.adapt.checkpoint import Checkpoint
from forge.errors import DamagedFileError, ForgeError
from forge.evolution.ids import parse_id
from forge.evolution.state import RunState
from forge.io import atomic_write_json, atomic_write_text, read_json

STATE_VERSION = 1


class RunDirError(ForgeError):
    """A run directory is missing, incomplete or belongs to something else."""


class RunStore:
    """Reads and writes one run directory."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    # --- paths -------------------------------------------------------------------------------
    @property
    def individuals_dir(self) -> Path:
        return self.root / "individuals"

    @property
    def llm_cache_dir(self) -> Path:
        return self.root / "llm_cache"

    def ind(self, ident: str) -> Path:
        return self.individuals_dir / ident

    def exists(self) -> bool:
        return (self.root / "state.json").is_file()

    # --- config and state --------------------------------------------------------------------
    def write_config(self, config: Mapping[str, Any]) -> None:
        from forge.evolution.settings import to_yaml

        atomic_write_json(self.root / "config.json", dict(config))
        atomic_write_text(self.root / "config.yaml", to_yaml(config))

    def read_config(self) -> dict[str, Any]:
        path = self.root / "config.json"
        if not path.is_file():
            raise RunDirError(f"{self.root} is not a FORGE run directory (no config.json); pass the --out folder of forge evolve")
        return read_json(path)

    def write_state(self, state: RunState) -> None:
        atomic_write_json(self.root / "state.json", {**state.to_dict(), "version": STATE_VERSION})

    def read_state(self) -> RunState:
        path = self.root / "state.json"
        if not path.is_file():
            raise RunDirError(f"{self.root} has no state.json; it is not a FORGE run, or it was killed before it started")
        state = read_json(path)
        if state.get("version") != STATE_VERSION:
            raise RunDirError(f"{self.root} was written by an incompatible FORGE version (state v{state.get('version')})")
        try:
            return RunState.from_dict(state)
        except (KeyError, TypeError, ValueError) as exc:
            raise DamagedFileError(f"{path} is damaged ({type(exc).__name__}: {exc}); restore it, or start the run "
                                   "again in another directory") from None

    def write_generations(self, summaries: list[Mapping[str, Any]]) -> None:
        atomic_write_json(self.root / "generations.json", list(summaries))

    def read_generations(self) -> list[dict[str, Any]]:
        path = self.root / "generations.json"
        return read_json(path) if path.is_file() else []

    # --- individuals -------------------------------------------------------------------------
    def write_proposal(self, ident: str, proposal: Any, plan: Mapping[str, Any]) -> None:
        """Everything the designer said for this child; ``proposal.json`` goes last (it marks it answered)."""
        d = self.ind(ident)
        atomic_write_text(d / "reward.py", proposal.source or "")
        atomic_write_json(d / "prompt.json", {"messages": _plain_messages(proposal.messages)})
        atomic_write_text(d / "response.txt", proposal.response or "")
        atomic_write_text(d / "rationale.txt", proposal.rationale or "")
        atomic_write_json(d / "lineage.json", _lineage(plan))
        atomic_write_json(
            d / "proposal.json",
            {
                "operator": proposal.operator or plan.get("operator"),
                "usage": dict(proposal.usage or {}),
                "repair_attempts": int(proposal.repair_attempts or 0),
                "error": proposal.error,
                "plan": dict(plan),
            },
        )

    def has_proposal(self, ident: str) -> bool:
        return (self.ind(ident) / "proposal.json").is_file()

    def read_proposal(self, ident: str) -> dict[str, Any]:
        meta = read_json(self.ind(ident) / "proposal.json")
        meta["source"] = (self.ind(ident) / "reward.py").read_text(encoding="utf-8")
        return meta

    def reward_source(self, ident: str) -> str:
        return (self.ind(ident) / "reward.py").read_text(encoding="utf-8")

    def rationale(self, ident: str) -> str:
        """The designer's own account of this child (an operator summary or the LLM's reasoning)."""
        path = self.ind(ident) / "rationale.txt"
        return path.read_text(encoding="utf-8") if path.is_file() else ""

    def write_result(self, ident: str, result: CandidateResult) -> None:
        """Checkpoint and metrics first, ``result.json`` last: its presence means the individual is done."""
        d = self.ind(ident)
        if result.checkpoint is not None:
            result.checkpoint.save(d / "checkpoint")
        atomic_write_json(d / "metrics.json", result.metrics)
        atomic_write_json(d / "component_stats.json", result.component_stats)
        atomic_write_json(
            d / "result.json",
            {
                "fitness": float(result.fitness),
                "evaluation": result.evaluation,
                "error": result.error,
                "env_steps": int(result.env_steps),
                "wall_time_s": float(result.wall_time_s),
                "has_checkpoint": result.checkpoint is not None,
                "attempts": int(result.attempts),
            },
        )

    def has_result(self, ident: str) -> bool:
        return (self.ind(ident) / "result.json").is_file()

    def read_result(self, ident: str) -> dict[str, Any]:
        return read_json(self.ind(ident) / "result.json")

    def read_lineage(self, ident: str) -> dict[str, Any]:
        return read_json(self.ind(ident) / "lineage.json")

    def component_stats(self, ident: str) -> Any:
        path = self.ind(ident) / "component_stats.json"
        return read_json(path) if path.is_file() else {}

    def checkpoint_bytes(self, ident: str) -> bytes | None:
        path = self.ind(ident) / "checkpoint"
        if not (path / "checkpoint.json").is_file():
            return None
        try:
            return Checkpoint.load(path).to_bytes()
        except Exception as exc:  # noqa: BLE001 - safetensors and JSON each fail their own way
            raise DamagedFileError(
                f"the checkpoint of {ident} ({path}) is damaged ({type(exc).__name__}); restore it from a copy: "
                "the children of this generation inherit it") from None

    def individual_ids(self) -> list[str]:
        if not self.individuals_dir.is_dir():
            return []
        return sorted(p.name for p in self.individuals_dir.iterdir() if p.is_dir() and not p.name.startswith("."))

    def finished_ids(self) -> list[str]:
        return [i for i in self.individual_ids() if self.has_result(i)]

    # --- summaries ---------------------------------------------------------------------------
    def costs(self, wall_time_s: float, pretraining_env_steps: int) -> dict[str, Any]:
        """Cost counters recomputed from the individuals on disk, so a resume never double counts."""
        steps = 0
        cand_wall = 0.0
        failed = 0
        tokens: dict[str, float] = {}
        for ident in self.individual_ids():
            if self.has_proposal(ident):
                usage = read_json(self.ind(ident) / "proposal.json").get("usage") or {}
                for k, v in usage.items():
                    if isinstance(v, (int, float)) and not isinstance(v, bool):
                        tokens[k] = tokens.get(k, 0) + v
            if self.has_result(ident):
                r = self.read_result(ident)
                steps += int(r.get("env_steps", 0))
                cand_wall += float(r.get("wall_time_s", 0.0))
                failed += r.get("error") is not None
        if "total_tokens" not in tokens and ("prompt_tokens" in tokens or "completion_tokens" in tokens):
            tokens["total_tokens"] = tokens.get("prompt_tokens", 0) + tokens.get("completion_tokens", 0)
        return {
            "candidate_env_steps": steps,
            "pretraining_env_steps": int(pretraining_env_steps),
            "total_env_steps": steps + int(pretraining_env_steps),
            "candidate_wall_time_s": round(cand_wall, 3),
            "wall_time_s": round(float(wall_time_s), 3),
            "llm_tokens": tokens,
            "failed_candidates": failed,
        }

    def ranked(self) -> list[tuple[str, float]]:
        """Successful individuals, fittest first (the earlier on a tie: the sort is stable)."""
        rows = []
        for ident in self.finished_ids():
            r = self.read_result(ident)
            if r.get("error") is None:
                rows.append((ident, float(r["fitness"])))
        return sorted(rows, key=lambda row: -row[1])

    def best(self) -> tuple[str, float] | None:
        """π*: the successful individual with the highest fitness (the earliest on a tie)."""
        ranked = self.ranked()
        return ranked[0] if ranked else None

    def policy_chain(self, ident: str) -> list[str]:
        """The individuals whose training produced ``ident``'s policy, oldest first (init_from links)."""
        chain = [ident]
        seen = {ident}
        while True:
            parent = self.read_lineage(chain[-1]).get("init_from")
            if not parent or parent in seen:
                break
            chain.append(parent)
            seen.add(parent)
        return chain[::-1]

    def write_winning_lineage(self) -> dict[str, Any] | None:
        best = self.best()
        if best is None:
            return None
        chain = self.policy_chain(best[0])
        rewards = []
        for n, ident in enumerate(chain):
            name = f"{n:02d}_{ident}.py"
            atomic_write_text(self.root / "winning_lineage" / name, self.reward_source(ident))
            rewards.append({
                "id": ident,
                "generation": parse_id(ident)[0],
                "fitness": float(self.read_result(ident)["fitness"]),
                "file": f"winning_lineage/{name}",
            })
        info = {"id": best[0], "fitness": best[1], "lineage": chain, "rewards": rewards}
        atomic_write_json(self.root / "winning_lineage.json", info)
        return info

    def read_winning_lineage(self) -> dict[str, Any] | None:
        path = self.root / "winning_lineage.json"
        return read_json(path) if path.is_file() else None


def _lineage(plan: Mapping[str, Any]) -> dict[str, Any]:
    return {
        "generation": plan.get("generation"),
        "island": plan.get("island"),
        "operator": plan.get("operator"),
        "reward_parents": list(plan.get("reward_parents") or []),
        "policy_parent": plan.get("policy_parent"),
        "init_from": plan.get("init_from"),
    }


def _plain_messages(messages: Iterable[Any] | None) -> list[Any]:
    out = []
    for m in messages or []:
        out.append(dict(m) if isinstance(m, Mapping) else {"content": str(m)})
    return out
