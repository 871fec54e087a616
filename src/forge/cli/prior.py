"""``forge pretrain`` and ``forge coverage``: thin wrappers over :mod:`forge.prior`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import List, Optional

import typer


def register(app: typer.Typer) -> None:
    from forge.cli.console import guard, out

    @app.command("pretrain")
    def pretrain_command(
        embodiment: str = typer.Option(..., "--embodiment", "-e", help="Embodiment to pretrain: cheetah, humanoid, adroit or a registered one."),
        out_dir: Path = typer.Option(..., "--out", "-o", help="Prior directory (created; a killed run resumes here)."),
        preset: str = typer.Option("cpu", "--preset", help="cpu (small nets, minutes on 2 cores) or paper (GPU sizes)."),
        explore_steps: Optional[int] = typer.Option(None, "--explore-steps", help="RND exploration env steps."),
        train_steps: Optional[int] = typer.Option(None, "--train-steps", help="HILP + SF gradient steps."),
        buffer: str = typer.Option("rnd", "--buffer", help="rnd, expert or rnd+expert."),
        expert: Optional[str] = typer.Option(
            None, "--expert", help="Minari dataset id or directory, a .npz of episodes, or a FORGE run directory (its fittest policies are recorded)."
        ),
        expert_episodes: Optional[int] = typer.Option(None, "--expert-episodes", help="How many expert episodes to use (default 100; 5 with a run directory)."),
        expert_top: int = typer.Option(1, "--expert-top", help="With a run directory as --expert: record its N fittest policies, episodes shared round-robin."),
        explore_from: Optional[Path] = typer.Option(
            None, "--explore-from", help="Reuse the RND episodes of this prior instead of exploring again (counted once in the cost)."
        ),
        seed: Optional[int] = typer.Option(None, "--seed", help="Random seed."),
        device: Optional[str] = typer.Option(None, "--device", help="auto, cpu or cuda[:N]."),
        overrides: Optional[List[str]] = typer.Option(None, "--set", help="Override any PriorConfig setting by its path, e.g. batch_size=128, explore.steps=5000, phi.lr=1e-4, rnd.hidden=128 (repeatable)."),
        checkpoint_every: int = typer.Option(
            10_000, "--checkpoint-every", help="Save exploration every N env steps and training every N gradient steps (0: only on Ctrl-C/SIGTERM); a rerun continues."
        ),
        quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bars."),
    ) -> None:
        """Pretrain a skill prior: RND exploration, optional expert data, then HILP features + SF agent."""
        from forge.prior import PriorConfig, pretrain
        from forge.prior.artifact import manifest_env_steps

        def run() -> None:
            given = {k: v for k, v in {"explore.steps": explore_steps, "train_steps": train_steps, "seed": seed, "device": device}.items() if v is not None}
            cfg = PriorConfig.from_preset(preset).with_strings(list(overrides or [])).replace(**given)
            demos, episodes, provenance = expert, expert_episodes, None
            if expert and "expert" not in buffer:
                from forge.errors import ForgeError

                raise ForgeError(f"--expert is only read with --buffer rnd+expert or --buffer expert (got --buffer {buffer})")
            if expert:
                from forge.bootstrap import collect_from_run, is_run_dir

                if is_run_dir(expert):
                    episodes = expert_episodes if expert_episodes is not None else 5
                    path, provenance = collect_from_run(expert, out_dir, episodes, top=expert_top,
                                                        explore_from=explore_from, seed=cfg.seed)
                    demos = str(path)
                    out.print(f"recorded {episodes} episode(s) of run {expert}'s fittest "
                              f"{', '.join(i['id'] for i in provenance['individuals'])} into {path}")
            prior = pretrain(embodiment, cfg, out_dir, buffer_variant=buffer, expert=demos,
                             expert_episodes=episodes, progress=not quiet, explore_from=explore_from,
                             provenance=provenance, checkpoint_every=checkpoint_every)
            t = prior.manifest.get("training", {})
            out.print(
                f"prior for [bold]{embodiment}[/] written to {out_dir}: {len(prior.buffer)} transitions, "
                f"{prior.buffer.num_episodes} episodes, {t.get('train', {}).get('grad_steps', 0)} gradient steps; "
                f"{manifest_env_steps(prior.manifest):,} env steps in all"
            )

        guard(run)

    @app.command("coverage")
    def coverage_command(
        prior: Path = typer.Argument(..., help="Prior directory written by forge pretrain."),
        as_json: bool = typer.Option(False, "--json", help="Print JSON instead of a table."),
    ) -> None:
        """Episodes, successes and extremes (max door hinge, max torso height) of a prior's buffer."""
        from rich.table import Table

        from forge.adapt.body_settings import read_body_settings, settings_line
        from forge.prior.coverage import exploration_line, features_line, health_line, prior_coverage, software_line

        report = guard(lambda: prior_coverage(prior))
        body = guard(lambda: read_body_settings(prior))
        report["finetune_settings"] = None if body is None else body.to_dict()
        if as_json:
            print(json.dumps(report, indent=2))
            return
        rows = report["sources"]
        base = ("episodes", "transitions", "terminated", "successes")
        extra = [k for k in next(iter(rows.values())) if k not in base]
        table = Table(title=f"buffer coverage: {report['embodiment']} ({report.get('buffer_variant')})")
        for col in ("buffer", *base, *extra):  # "terminated" shown as "ended", so the table fits 80 columns
            table.add_column("ended" if col == "terminated" else col)
        for name, row in rows.items():
            table.add_row(name, *[("-" if row[c] is None else f"{row[c]:.3f}" if isinstance(row[c], float) else str(row[c]))
                                  for c in (*base, *extra)])
        out.print(table)
        out.print(exploration_line(report.get("exploration")), highlight=False)
        out.print(health_line(report.get("health")), highlight=False)
        out.print(features_line(report.get("phi_input_columns"), report.get("obs_dim"), report.get("observation_layout") or {}),
                  highlight=False)
        out.print(settings_line(body), highlight=False)
        out.print(software_line(report.get("software"), report.get("earlier_software")), highlight=False)
