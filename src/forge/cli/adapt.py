"""``forge evaluate`` and ``forge bench finetune``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer


def register(app: typer.Typer) -> None:
    from forge.cli.console import guard, out
    from forge.cli.console import out as stdout

    @app.command("evaluate")
    def evaluate_command(
        checkpoint: Path = typer.Argument(..., help="A checkpoint folder (or an individual's folder in a run)."),
        task: str = typer.Option(..., "--task", help="Task to evaluate on."),
        episodes: Optional[int] = typer.Option(None, "--episodes", help="Evaluation episodes (default: the task's)."),
        seed: int = typer.Option(10_000, "--seed", help="Seed of the first evaluation episode."),
        video: Optional[Path] = typer.Option(None, "--video", help="Also write a rollout video (.mp4)."),
        video_steps: Optional[int] = typer.Option(None, "--video-steps", help="Stop the video episode after this many steps."),
        device: str = typer.Option("cpu", "--device", help="cpu or cuda."),
        as_json: bool = typer.Option(False, "--json", help="Print JSON."),
    ) -> None:
        """Fitness of a saved policy with deterministic actions; optionally a rollout video."""

        def run() -> None:
            from forge.device import resolve_device
            from forge.adapt.policy import policy_from_any
            from forge.tasks import evaluate, get_task

            spec = get_task(task)
            policy, _meta = policy_from_any(str(checkpoint), spec, resolve_device(device))
            result = evaluate(spec, policy, episodes, seed=seed)
            payload = result.to_dict() | {"task": spec.name}
            if video is not None:
                from forge.adapt.video import record_video

                payload["video"] = str(record_video(spec, policy, video, seed=seed, max_steps=video_steps))
            if as_json:
                print(json.dumps(payload, indent=2))
            else:
                out.print(
                    f"[bold]{spec.name}[/]: fitness {result.fitness:.4f} "
                    f"(episodes {len(result.episode_fitness)}, mean length {result.mean_length:.0f})"
                )
                if video is not None:
                    out.print(f"video: {payload['video']}")

        guard(run)

    @app.command("collect")
    def collect_command(
        source: Path = typer.Argument(..., help="A run directory (its fittest policy), an individual's folder, a checkpoint, "
                                      "or a prior directory (its pi0 for a random skill per episode)."),
        task: str = typer.Option(..., "--task", help="Task whose env the episodes are recorded in."),
        episodes: int = typer.Option(10, "--episodes", help="Episodes to record."),
        out: Path = typer.Option(..., "--out", help="Output .npz (what `forge pretrain --expert FILE.npz` reads)."),
        seed: int = typer.Option(0, "--seed", help="Reset seed of the first episode (and, for a prior, of its skills)."),
        skill_noise: float = typer.Option(0.2, "--skill-noise", help="With a prior: Gaussian noise on pi0's [-1, 1] actions."),
        device: str = typer.Option("cpu", "--device", help="cpu or cuda."),
    ) -> None:
        """Record episodes of a trained policy (or of a prior's skills), with every reward input, as data for pretraining."""

        def run() -> None:
            from forge.device import resolve_device
            from forge.prior import collect_episodes
            from forge.prior.artifact import MANIFEST, open_prior
            from forge.tasks import get_task

            spec = get_task(task)
            if (source / MANIFEST).is_file():  # a prior: a round of skill-conditioned exploration
                from forge.prior.skill_rollouts import skill_policies

                prior = open_prior(source, spec.embodiment, resolve_device(device))
                policy, tag, what = skill_policies(prior, episodes, skill_noise, seed), "skill", "random-skill "
            else:
                from forge.adapt.policy import policy_from_any

                policy, _meta = policy_from_any(str(source), spec, resolve_device(device))
                tag, what = "expert", ""
            path = collect_episodes(spec, policy, episodes, seed, out, source=tag)
            stdout.print(f"wrote {episodes} {what}episode(s) of {spec.name} to {path}")

        guard(run)

    bench = typer.Typer(help="Throughput benchmarks.", no_args_is_help=True)
    app.add_typer(bench, name="bench")

    @bench.command("finetune")
    def bench_finetune_command(
        task: str = typer.Option("cheetah-run", "--task", help="Task to benchmark on."),
        steps: int = typer.Option(3000, "--steps", help="Env steps per learner."),
        prior: Optional[Path] = typer.Option(None, "--prior", help="Use this prior (default: an untrained one of equal size)."),
        as_json: bool = typer.Option(False, "--json", help="Print JSON."),
    ) -> None:
        """FORGE fine-tuning vs SB3 SAC env-steps/s at equal network size (2x256, batch 256), one process."""

        def run() -> None:
            from forge.adapt.bench import finetune_vs_sac

            result = finetune_vs_sac(task, steps, prior_dir=prior)
            if as_json:
                print(json.dumps(result, indent=2))
            else:
                out.print(
                    f"{task}: FORGE {result['forge_steps_per_s']:.0f} env-steps/s, "
                    f"SB3 SAC {result['sb3_steps_per_s']:.0f} env-steps/s, ratio {result['ratio']:.2f}x"
                )

        guard(run)
