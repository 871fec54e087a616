"""``forge evolve`` and ``forge resume``: parse options, build a RunConfig, call the loop."""

from __future__ import annotations

import time
from pathlib import Path
from typing import List, Optional

import typer

from forge.cli.console import console
from forge.errors import ConfigError



def _task_files(ctx: typer.Context) -> list[str]:
    root = ctx.find_root()
    files = root.params.get("task_file") if root is not None else None
    return [str(Path(f).resolve()) for f in files or []]


def register(app: typer.Typer) -> None:
    from forge.cli.console import guard

    @app.command("evolve")
    def evolve_command(
        ctx: typer.Context,
        task: Optional[str] = typer.Option(None, "--task", help="Task name (see forge tasks)."),
        prior: Optional[Path] = typer.Option(None, "--prior", help="Skill prior directory from forge pretrain."),
        method: Optional[str] = typer.Option(
            None, "--method",
            help="forge-island (default), forge-elite, revolve-auto, inherit-only, prior-only, no-fitness."),
        designer: Optional[str] = typer.Option(
            None, "--designer", help="llm, mutate or scripted (default: llm if FORGE_LLM_BASE_URL is set, else mutate)."),
        reward_file: Optional[List[Path]] = typer.Option(None, "--reward-file", help="Reward file for the scripted designer; repeatable."),
        generations: Optional[int] = typer.Option(None, "--generations", help="Generations (7)."),
        population: Optional[int] = typer.Option(None, "--population", help="Individuals per generation (16)."),
        islands: Optional[int] = typer.Option(None, "--islands", help="Islands (4)."),
        capacity: Optional[int] = typer.Option(None, "--capacity", help="Members per island (8)."),
        budget: Optional[int] = typer.Option(None, "--budget", help="Env steps per individual (5000; paper 500000)."),
        seed: Optional[int] = typer.Option(None, "--seed", help="Run seed (0)."),
        executor: Optional[str] = typer.Option(None, "--executor", help="serial (default) or ray."),
        ray_address: Optional[str] = typer.Option(None, "--ray-address", help="Ray cluster address (implies --executor ray)."),
        gpus_per_candidate: Optional[float] = typer.Option(None, "--gpus-per-candidate", help="GPUs each Ray task holds (e.g. 0.5)."),
        out: Optional[Path] = typer.Option(None, "--out", help="Run directory (default runs/<task>-<method>-<time>)."),
        set_: Optional[List[str]] = typer.Option(None, "--set", help="Override any setting: key=value (repeatable)."),
        config: Optional[Path] = typer.Option(None, "--config", help="YAML file of settings."),
    ) -> None:
        """Co-evolve reward programs and policies on a task; writes a resumable run directory."""
        from forge.evolution.loop import run_evolution
        from forge.evolution.store import RunStore
        from forge.evolution.view import RichObserver

        def go() -> None:
            from forge.evolution.settings import build_run_config

            cfg = build_run_config(
                task=task, prior=prior, method=method, designer=designer, reward_files=reward_file,
                generations=generations, population=population, islands=islands, capacity=capacity, budget=budget,
                seed=seed, executor=executor, ray_address=ray_address, gpus_per_candidate=gpus_per_candidate,
                overrides=set_, config_file=config, task_files=_task_files(ctx),
            )
            if cfg.adapt_from_prior:
                adapt = cfg.adapt_config()
                given = ", ".join(f"{k}={getattr(adapt, k)}" for k in cfg.adapt_from_prior)
                console.print(f"fine-tuning settings from the prior's finetune_settings.json: {given} "
                              "(--set adapt.KEY=... overrides them)")
            run_dir = out or Path("runs") / f"{cfg.task}-{cfg.evolution.method}-{time.strftime('%Y%m%d-%H%M%S')}"
            if RunStore(run_dir).exists():
                raise ConfigError(f"{run_dir} already holds a run; continue it with `forge resume {run_dir}` or pick another --out")
            observer = RichObserver(console)
            try:
                run_evolution(cfg, run_dir, observer=observer)
            finally:
                observer.stop()
            console.print(f"run directory: {run_dir}   (report: forge report {run_dir})")

        guard(go)

    @app.command("resume")
    def resume_command(
        run: Path = typer.Argument(..., help="Run directory of a killed or interrupted forge evolve."),
        executor: Optional[str] = typer.Option(None, "--executor", help="Run the rest on serial or ray."),
        ray_address: Optional[str] = typer.Option(None, "--ray-address", help="Ray cluster address."),
        generations: Optional[int] = typer.Option(
            None, "--generations", help="Run to this many generations in all (extends a finished run: post-peak study)."),
    ) -> None:
        """Continue a run without redoing finished individuals or re-asking the designer."""
        from forge.evolution.resume import executor_overrides, resume_run
        from forge.evolution.view import RichObserver

        def go() -> None:
            observer = RichObserver(console)
            try:
                resume_run(run, observer=observer, executor_overrides=executor_overrides(executor, ray_address),
                           generations=generations)
            finally:
                observer.stop()
            console.print(f"run directory: {run}   (report: forge report {run})")

        guard(go)
