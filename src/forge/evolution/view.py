"""The live progress view (rich) and the per-generation summary table."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Mapping

from rich.console import Console, Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

from forge.adapt.candidate import CandidateResult
from forge.evolution.loop import LoopObserver, RunOutcome


def generation_table(summary: Mapping[str, Any]) -> Table:
    """One row per child: island, operator, fitness, episode length, accepted, reward parents, and whose
    policy it inherited ("-": a fresh start from π0, or from scratch for SAC)."""
    g = summary["generation"]
    best = summary.get("best")
    table = Table(title=f"generation {g}: best {_f(best)}, mean {_f(summary.get('mean'))}, "
                        f"accepted {summary.get('accepted', 0)}, failed {summary.get('failed', 0)}"
                        + (", migration" if summary.get("migration") else ""))
    short = {"initial": "init", "mutation": "mut", "crossover": "cross"}
    for col, just in (("id", "left"), ("isl", "right"), ("op", "left"), ("fitness", "right"), ("len", "right"),
                      ("acc", "center"), ("parents", "left"), ("inherits", "left")):
        table.add_column(col, justify=just, no_wrap=col != "parents")  # type: ignore[arg-type]
    for row in summary["children"]:
        fit = "[red]failed[/]" if row.get("error") else _f(row["fitness"])
        table.add_row(
            row["id"], str(row["island"]), short.get(row["operator"], row["operator"]), fit,
            "-" if row.get("mean_length") is None else f"{row['mean_length']:.0f}", "yes" if row["accepted"] else "-",
            " ".join(row.get("reward_parents") or []) or "-", row.get("init_from") or "-",
        )
    return table


def _f(x: Any) -> str:
    return "-" if x is None else f"{float(x):.4g}"


class RichObserver(LoopObserver):
    """Live line: generation, candidates running/done, env steps per second, best fitness so far."""

    def __init__(self, console: Console | None = None, generations: int = 0) -> None:
        self.console = console or Console(stderr=True)
        self.generations = generations
        self.live: Live | None = None
        self.gen = 0
        self.total = 0
        self.done = 0
        self.running: dict[str, int] = {}
        self.steps_done = 0
        self.t0 = time.monotonic()
        self.best: float | None = None
        self.failed = 0
        self.retried = 0

    def _render(self) -> Group:
        elapsed = max(1e-6, time.monotonic() - self.t0)
        steps = self.steps_done + sum(self.running.values())
        line = Text.assemble(
            ("generation ", "bold"), f"{self.gen + 1}/{self.generations}  ",
            ("running ", "bold"), f"{len(self.running)}  ",
            ("done ", "bold"), f"{self.done}/{self.total}  ",
            ("failed ", "bold"), f"{self.failed}  ",
            *((("retried ", "bold"), f"{self.retried}  ") if self.retried else ()),
            ("steps/s ", "bold"), f"{steps / elapsed:,.0f}  ",
            ("best so far ", "bold"), _f(self.best),
        )
        return Group(line)

    def _refresh(self) -> None:
        if self.live is not None:
            self.live.update(self._render())

    def run_start(self, config: Any, run_dir: Path, generation: int) -> None:
        self.generations = config.evolution.generations
        self.console.print(f"[bold]FORGE[/] {config.evolution.method} on {config.task} -> {run_dir}")
        self.live = Live(self._render(), console=self.console, refresh_per_second=4, transient=True)
        self.live.start()

    def generation_start(self, generation: int, total: int, todo: int) -> None:
        self.gen, self.total, self.done, self.running = generation, total, total - todo, {}
        self._refresh()

    def candidate_event(self, kind: str, ident: str, steps: int) -> None:
        if kind == "retry":  # its worker or node was lost; it trains again from the start
            self.retried += 1
        self.running[ident] = steps
        self._refresh()

    def candidate_done(self, ident: str, result: CandidateResult) -> None:
        self.running.pop(ident, None)
        self.done += 1
        self.steps_done += int(result.env_steps)
        if result.error is not None:
            self.failed += 1
        elif self.best is None or result.fitness > self.best:
            self.best = result.fitness
        self._refresh()

    def generation_end(self, summary: Mapping[str, Any]) -> None:
        if summary.get("best_so_far") is not None:
            self.best = summary["best_so_far"]
        self.console.print(generation_table(summary))
        self._refresh()

    def run_end(self, outcome: RunOutcome) -> None:
        self.stop()
        c = outcome.costs
        self.console.print(
            f"[bold green]done[/]: best fitness {_f(outcome.best_fitness)} ({outcome.best_id}); "
            f"lineage {' -> '.join(outcome.winning_lineage) or '-'}; env steps {c.get('total_env_steps', 0):,} "
            f"(pretraining {c.get('pretraining_env_steps', 0):,}); wall {c.get('wall_time_s', 0):.0f} s; "
            f"LLM tokens {c.get('llm_tokens', {}).get('total_tokens', 0)}"
        )

    def stop(self) -> None:
        if self.live is not None:
            self.live.stop()
            self.live = None
