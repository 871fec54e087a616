"""Why does fine-tuning leave a good zero-shot start? Measurements of a prior's pi(., z*) under one reward.

When pi0 already does what the fitness asks and fine-tuning undoes it, the cause can be the evaluation
(too few episodes to tell), the skill (the behaviour changes a lot with small changes of z, so every
refit of z* moves it), the critic (its gradient points somewhere wrong) or the reward (the critic is
right, and the reward prefers something else). This script measures each, for any task, reward program
and prior:

1. ``zero_shot``: fitness, reward return and effort of every deterministic evaluation episode;
2. ``rotations``: fitness when z* is turned by a few degrees in random directions;
3. ``refit``: how far refits of z* on the child's own rows (``--refit-steps`` env steps of the frozen
   start, refitted every ``refit_every``) turn z*, and the fitness at the refitted z*;
4. ``critic``: after policy evaluation of the start (the actor frozen, z* fixed) for ``--evaluate-steps``
   env steps, how the critic's Q(s, a) on the deterministic episodes compares with their discounted
   returns of the reward;
5. ``pushes``: return and fitness when every action moves a step of the given length along that
   critic's dQ/da, the direction the fine-tuned actor climbs: does it raise the reward, the fitness,
   or one without the other?
6. ``probes``: the start's probe score (the first ``keep_best_probe_steps`` deterministic steps, as the
   probing keeper scores a copy) from the probe start of each of ``--probe-seeds`` fine-tuning seeds:
   their spread is one probe's noise, the size of a ``keep_best_margin`` (docs/adapt.md).
7. ``reach``: how far the prior's skill space itself goes under this fitness. Skills z* turned by
   ``--reach-angles`` (``--reach-directions`` each) and ``--reach-random`` skills in uniformly random
   directions, all at z*'s length, each screened zero-shot on ``--reach-episodes`` episodes; the best
   ``--reach-recheck`` and z* are then scored again on ``--episodes`` episodes of other seeds, so the
   screen's luck (the best of many noisy scores is optimistic) is seen. When no skill does much better
   than z*, the start is limited by what pi0 can do, not by how z* was inferred. With
   ``--reach-finetune BUDGET`` the skill that rechecked best is then fine-tuned, held as the actor's
   skill through every refit while the reward's weights are refitted as usual (so the critic values
   pi(., z) under the reward: psi(s, a, z)^T w), beside the plain fine-tuning from z*, on
   ``--reach-seeds`` seeds (0, 1, ...: a learning curve's seeds): does a better skill, if a search found
   it, also end better?

Usage (what benchmarks/RESULTS.md records):

    python benchmarks/start_diagnosis.py --task-file examples/ant.py --task ant-distance \\
        --reward-file examples/ant_reward.py --prior P --set skill_intercept=true --out ant-start.json
    python benchmarks/start_diagnosis.py --task humanoid-locomotion --task-option fitness_horizon=full \\
        --reward forward_alive --prior P --probe-seeds 20 --out humanoid-start.json
    python benchmarks/start_diagnosis.py --task humanoid-locomotion --task-option fitness_horizon=full \\
        --reward forward_alive --prior P --refit-steps 0 --evaluate-steps 0 --pushes --rotations \\
        --reach-random 40 --reach-angles 15 30 60 --reach-directions 10 --reach-finetune 10000 --out humanoid-reach.json

The JSON goes to ``--out`` (written atomically); a short summary is printed. One torch thread.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

EVAL_SEED = 10_000  # the evaluation seeds every learner's fitness uses
TRUNCATED_TAIL = 200  # steps of a truncated episode left out of the critic comparison (4 horizons at 0.98)
RECHECK_SEED = 20_000  # the reach measurement's second look uses episodes none of the screen's used


def discounted_returns(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """G_t = sum_k gamma^k r_{t+k} to the end of the episode."""
    out = np.zeros(len(rewards), dtype=np.float64)
    acc = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        acc = float(rewards[t]) + gamma * acc
        out[t] = acc
    return out


def rotated(z: torch.Tensor, degrees: float, generator: torch.Generator) -> torch.Tensor:
    """z turned by ``degrees`` towards a random direction orthogonal to it, at the same length."""
    u = torch.randn(z.shape, generator=generator, dtype=z.dtype)
    u = u - (u @ z) / (z @ z) * z
    u = u / u.norm() * z.norm()
    angle = math.radians(degrees)
    return math.cos(angle) * z + math.sin(angle) * u


def random_direction(z: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """A skill in a uniformly random direction, at z's length."""
    u = torch.randn(z.shape, generator=generator, dtype=z.dtype)
    return u / u.norm() * z.norm()


def degrees_between(a: torch.Tensor, b: torch.Tensor) -> float:
    a, b = a.double(), b.double()  # float32 puts a skill 0.03 deg from itself
    cosine = float(a @ b / (a.norm() * b.norm()))
    return math.degrees(math.acos(max(-1.0, min(1.0, cosine))))


def reach_candidates(z: torch.Tensor, angles: list[float], directions: int, random: int,
                     generator: torch.Generator) -> list[tuple[str, torch.Tensor]]:
    """The skills the reach measurement screens, z* first, each with a label that says where it came from."""
    out = [("z*", z)]
    for degrees in angles:
        out += [(f"turned {degrees:g} deg #{k}", rotated(z, degrees, generator)) for k in range(directions)]
    out += [(f"random #{k}", random_direction(z, generator)) for k in range(random)]
    return out


def held_skill_tuner(prior, task, reward, config, skill: torch.Tensor, seed: int):
    """A fine-tuner whose actor acts with ``skill`` from the first step to the last: refits of z* change the
    reward's weights (``fit.z``) the critic values actions with, never the skill (``fit.z_hat``)."""
    from forge.adapt.finetune import SFFineTuner

    class HeldSkillFineTuner(SFFineTuner):
        def __init__(self) -> None:
            super().__init__(prior, task, reward, config, seed=seed)
            self.held = skill.to(self.fit.z_hat)
            self.fit = dataclasses.replace(self.fit, z_hat=self.held)

        def refit(self, online, start: int, stop: int) -> None:
            super().refit(online, start, stop)
            self.fit = dataclasses.replace(self.fit, z_hat=self.held)

    return HeldSkillFineTuner()


def finetune_from(prior, task, reward, config, skills: dict[str, torch.Tensor | None], budget: int, seeds: int,
                  episodes: int) -> dict[str, Any]:
    """Fitness after ``budget`` env steps of fine-tuning, per seed, from each skill (None: z*, the plain
    fine-tuner), scored on the evaluation episodes as a learning curve's mark is."""
    from forge.adapt.finetune import SFFineTuner
    from forge.tasks import evaluate

    out = {"budget": budget, "episodes": episodes, "starts": {}}
    for label, skill in skills.items():
        rows = []
        for seed in range(seeds):
            tuner = (SFFineTuner(prior, task, reward, config, seed=seed) if skill is None
                     else held_skill_tuner(prior, task, reward, config, skill, seed))
            tuner.train(budget)
            kept = tuner.keeper and tuner.keeper.choice()
            rows.append({"seed": seed, "fitness": evaluate(task, tuner.returned_policy(), episodes, seed=EVAL_SEED).fitness,
                         "kept_from": getattr(kept, "env_steps", None),
                         # None for the plain fine-tuner, whose skill follows the refits of z*
                         "skill_held": None if skill is None else bool(torch.equal(tuner.fit.z_hat.cpu(), skill.cpu()))})
        out["starts"][label] = {"seeds": rows, "mean": float(np.mean([r["fitness"] for r in rows]))}
    return out


def skill_score(tuner, task, reward, z: torch.Tensor, episodes: int, seed: int = EVAL_SEED) -> dict[str, Any]:
    """:func:`summary` of the tuner's actor acting deterministically with skill ``z``."""
    from forge.adapt.policy import skill_policy
    from forge.tasks.rollout import rollout

    eps = rollout(task, skill_policy(tuner.actor, z.to(tuner.device), task, tuner.device), episodes, seed=seed)
    return summary(describe(task, reward, eps))


def reach_wanted(random: int, angles: list[float], directions: int) -> bool:
    """Whether the reach measurement has any skill to screen besides z*."""
    return bool(random or (angles and directions))


def skill_reach(tuner, task, reward, angles: list[float], directions: int, random: int, screen_episodes: int,
                recheck: int, recheck_episodes: int, generator: torch.Generator
                ) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    """Screen the candidates of :func:`reach_candidates` zero-shot, then score the best ``recheck`` and z*
    again on fresh episodes (:data:`RECHECK_SEED`); the measurement, and the rechecked skills by label."""
    z_star = tuner.fit.z_hat.cpu()
    screened = []
    for label, z in reach_candidates(z_star, angles, directions, random, generator):
        s = skill_score(tuner, task, reward, z, screen_episodes)
        screened.append({"label": label, "degrees": degrees_between(z, z_star), "fitness": s["fitness"],
                         "return": s["return"], "length": float(np.mean([e["length"] for e in s["episodes"]])), "z": z})
    ranked = sorted(screened, key=lambda c: -c["fitness"])
    second = [c for c in ranked if c["label"] != "z*"][:recheck] + [screened[0]]
    rechecked = [{"label": c["label"], "screen_fitness": c["fitness"],
                  **skill_score(tuner, task, reward, c["z"], recheck_episodes, RECHECK_SEED)} for c in second]
    others = [c["fitness"] for c in screened[1:]]
    best = max(rechecked, key=lambda c: c["fitness"])
    result = {"screen_episodes": screen_episodes, "recheck_episodes": recheck_episodes,
              "screened": [{k: v for k, v in c.items() if k != "z"} for c in ranked],
              "share_above_z_star": float(np.mean([f > screened[0]["fitness"] for f in others])) if others else float("nan"),
              "rechecked": rechecked, "best_rechecked": {k: v for k, v in best.items() if k != "episodes"}}
    return result, {c["label"]: c["z"] for c in second}


def describe(task, reward, episodes) -> list[dict[str, float]]:
    """Per episode: the task's fitness, the candidate reward's return, length and mean squared action (env units)."""
    rows = []
    for e in episodes:
        rewards, _ = reward.batch_reward(e.reward_inputs)
        rows.append({"fitness": float(task.fitness(e.signals)), "return": float(np.sum(rewards)), "length": e.length,
                     "mean_sq_action": float(np.mean(np.sum(np.square(e.actions), axis=-1)))})
    return rows


def summary(rows: list[dict[str, float]]) -> dict[str, Any]:
    return {"fitness": float(np.mean([r["fitness"] for r in rows])), "return": float(np.mean([r["return"] for r in rows])),
            "episodes": rows}


def pushed_policy(tuner, push: float) -> Callable[[np.ndarray], np.ndarray]:
    """The deterministic policy with every action moved ``push`` along the critic's normalised dQ/da."""
    if not push:
        return tuner.policy()
    z, z_hat, residual = tuner.fit.z, tuner.fit.z_hat, tuner.cfg.residual_critic

    def act(obs: np.ndarray) -> np.ndarray:
        o = torch.as_tensor(obs, dtype=torch.float32, device=tuner.device)[None]
        with torch.no_grad():
            a = tuner.actor(o, z_hat[None])
        a.requires_grad_(True)
        q = tuner.sf.value(o, a, z_hat, z, residual=residual).min(0).values.sum()
        (grad,) = torch.autograd.grad(q, a)
        a = (a + push * grad / grad.norm().clamp_min(1e-8)).clamp(-1.0, 1.0)
        return tuner.scale.to_env(a.detach()[0].cpu().numpy())

    return act


def critic_against_returns(tuner, task, reward, episodes, gamma: float, tail: int) -> dict[str, float]:
    """Q(s_t, a_t) against G_t on the deterministic episodes. A truncated episode's last ``tail`` steps are
    left out: their returns lack the future the critic values."""
    qs, gs = [], []
    for e in episodes:
        rewards, _ = reward.batch_reward(e.reward_inputs)
        g = discounted_returns(np.asarray(rewards, dtype=np.float64), gamma)
        keep = e.length if e.terminated else max(e.length - tail, 0)
        if keep == 0:
            continue
        obs = torch.as_tensor(e.observations[:keep], dtype=torch.float32, device=tuner.device)
        act = torch.as_tensor(tuner.scale.from_env(e.actions[:keep]), dtype=torch.float32, device=tuner.device)
        with torch.no_grad():
            q = tuner.sf.value(obs, act.clamp(-1.0, 1.0), tuner.fit.z_hat, tuner.fit.z,
                               residual=tuner.cfg.residual_critic).min(0).values
        qs.append(q.cpu().numpy())
        gs.append(g[:keep])
    if not qs:
        return {"steps_compared": 0}
    q, g = np.concatenate(qs), np.concatenate(gs)
    corr = float(np.corrcoef(q, g)[0, 1]) if q.std() > 0 and g.std() > 0 else float("nan")
    return {"steps_compared": int(q.size), "correlation": corr, "q_mean": float(q.mean()), "return_mean": float(g.mean()),
            "q_std": float(q.std()), "return_std": float(g.std())}


def refit_turn(prior, task, reward, config, steps: int, episodes: int, seed: int) -> dict[str, Any]:
    """Collect ``steps`` env steps with the frozen start, refitting z* as fine-tuning does; the angle it
    turned and the fitness at the refitted skill."""
    from forge.adapt.finetune import SFFineTuner
    from forge.tasks.rollout import rollout

    frozen = dataclasses.replace(config, train_actor=False)
    tuner = SFFineTuner(prior, task, reward, frozen, seed=seed)
    before = tuner.fit.z_hat.clone()
    tuner.train(steps)
    after = tuner.fit.z_hat
    cosine = float(before @ after / (before.norm() * after.norm()))
    eps = rollout(task, tuner.policy(), episodes, seed=EVAL_SEED)
    return {"steps": steps, "refit_every": config.refit_every, "cosine": cosine,
            "degrees": math.degrees(math.acos(max(-1.0, min(1.0, cosine)))), **summary(describe(task, reward, eps))}


def probe_spread(task, policy, steps: int, seeds: int) -> dict[str, Any]:
    """The policy's probe score from the probe start of fine-tuning seeds 0 .. ``seeds`` - 1 (the keeper's
    first probe of seed s starts from the env reset with seed s), over its first ``steps`` steps (0: the
    whole episode), scored by the task's fitness as a probe part is."""
    from forge.tasks.rollout import run_episode

    env = task.make_env()
    scores, lengths = [], []
    try:
        for s in range(seeds):
            e = run_episode(task, env, policy, seed=s)
            part = {k: v[:steps] for k, v in e.signals.items()} if steps else e.signals
            scores.append(float(task.fitness(part)))
            lengths.append(min(e.length, steps) if steps else e.length)
    finally:
        env.close()
    return {"steps": steps, "scores": scores, "lengths": lengths, "mean": float(np.mean(scores)),
            "std": float(np.std(scores, ddof=1)) if len(scores) > 1 else float("nan")}


def diagnose(task, reward, prior, config, episodes: int, rotations: list[float], directions: int,
             evaluate_steps: int, pushes: list[float], seed: int = 0, refit_steps: int = 0,
             probe_seeds: int = 0, reach: dict[str, Any] | None = None) -> dict[str, Any]:
    from forge.adapt.finetune import SFFineTuner
    from forge.tasks.rollout import rollout

    torch.manual_seed(seed)
    # the start as fine-tuning sees it; then policy evaluation of exactly that start
    evaluation = dataclasses.replace(config, train_actor=False, refit_every=10**9)
    tuner = SFFineTuner(prior, task, reward, evaluation, seed=seed)
    out: dict[str, Any] = {"skill_r2": tuner.fit.r2, "settings": config.to_dict()}
    start = rollout(task, tuner.policy(), episodes, seed=EVAL_SEED)
    out["zero_shot"] = summary(describe(task, reward, start))
    if probe_seeds:
        out["probes"] = probe_spread(task, tuner.policy(), tuner.cfg.keep_best_probe_steps, probe_seeds)
    generator = torch.Generator().manual_seed(seed)
    out["rotations"] = []
    for degrees in rotations:
        for k in range(directions):
            z = rotated(tuner.fit.z_hat.cpu(), degrees, generator)
            out["rotations"].append({"degrees": degrees, "direction": k, **skill_score(tuner, task, reward, z, episodes)})
    if reach and reach_wanted(reach["random"], reach["angles"], reach["directions"]):  # before training moves the actor
        out["reach"], skills = skill_reach(tuner, task, reward, reach["angles"], reach["directions"], reach["random"],
                                           reach["episodes"], reach["recheck"], episodes, generator)
        best = out["reach"]["best_rechecked"]["label"]
        if reach.get("finetune"):
            starts = {"z*": None} if best == "z*" else {"z*": None, best: skills[best]}
            out["reach"]["finetuned"] = finetune_from(prior, task, reward, config, starts, reach["finetune"],
                                                      reach["seeds"], episodes)
    if refit_steps:
        out["refit"] = refit_turn(prior, task, reward, config, refit_steps, episodes, seed)
    tuner.train(evaluate_steps)
    out["critic"] = {"evaluation_steps": evaluate_steps,
                     **critic_against_returns(tuner, task, reward, start, config.gamma, tail=TRUNCATED_TAIL)}
    out["pushes"] = []
    for push in pushes:
        eps = rollout(task, pushed_policy(tuner, push), episodes, seed=EVAL_SEED)
        out["pushes"].append({"step": push, **summary(describe(task, reward, eps))})
    return out


def print_summary(result: dict[str, Any]) -> None:
    from forge.numbers import decimals_for

    zs = result["zero_shot"]
    f = decimals_for([zs["fitness"]])  # the humanoid's 0.028 m/s would read 0.03 at two decimals
    print(f"skill fit R^2 {result['skill_r2']:.2f}")
    print(f"zero-shot: fitness {zs['fitness']:.{f}f} (per episode " +
          " / ".join(f"{e['fitness']:.{f}f}" for e in zs["episodes"]) + f"), return {zs['return']:.1f}")
    for r in result["rotations"]:
        print(f"z* turned {r['degrees']:g} deg, direction {r['direction']}: fitness {r['fitness']:.{f}f}, return {r['return']:.1f}")
    if "refit" in result:
        r = result["refit"]
        print(f"refits over {r['steps']} steps turned z* by {r['degrees']:.1f} deg: fitness {r['fitness']:.{f}f}, "
              f"return {r['return']:.1f}")
    c = result["critic"]
    if c.get("steps_compared"):
        print(f"critic after {c['evaluation_steps']} steps of policy evaluation: corr(Q, G) {c['correlation']:.2f} "
              f"(Q mean {c['q_mean']:.1f}, G mean {c['return_mean']:.1f}, {c['steps_compared']} steps)")
    if "probes" in result:
        p = result["probes"]
        print(f"the start probed ({p['steps'] or 'whole'} steps) from {len(p['scores'])} fine-tuning seeds' starts: "
              f"mean {p['mean']:.4f}, std {p['std']:.4f} (one probe's noise: a keep_best_margin of about that)")
    if "reach" in result:
        r = result["reach"]
        best, z_star = r["screened"][0], next(c for c in r["screened"] if c["label"] == "z*")
        print(f"skill reach, {len(r['screened'])} skills on {r['screen_episodes']} episodes each: z* {z_star['fitness']:.{f}f}, "
              f"best {best['fitness']:.{f}f} ({best['label']}), {r['share_above_z_star']:.0%} of the others above z*")
        for c in r["rechecked"]:
            print(f"  rechecked on {r['recheck_episodes']} other episodes: {c['label']}: {c['fitness']:.{f}f} "
                  f"(screened {c['screen_fitness']:.{f}f})")
        if "finetuned" in r:
            for label, start in r["finetuned"]["starts"].items():
                print(f"  fine-tuned {r['finetuned']['budget']} steps from {label}: " +
                      " / ".join(f"{row['fitness']:.{f}f}" for row in start["seeds"]) + f", mean {start['mean']:.{f}f}")
    for p in result["pushes"]:
        effort = np.mean([e["mean_sq_action"] for e in p["episodes"]])
        print(f"actions pushed {p['step']:g} along dQ/da: return {p['return']:.1f}, fitness {p['fitness']:.{f}f}, "
              f"mean squared action {effort:.2f}")


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", required=True, help="task name (built in, or registered by --task-file)")
    parser.add_argument("--task-file", dest="task_files", action="append", default=[])
    parser.add_argument("--task-option", dest="task_options", action="append", default=[], metavar="KEY=VALUE",
                        help="option of a built-in task, e.g. fitness_horizon=full")
    parser.add_argument("--reward-file", default=None, help="reward program file (default: --reward, a starter)")
    parser.add_argument("--reward", default=None, help="starter name of the task")
    parser.add_argument("--prior", required=True)
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="fine-tuning setting (AdaptConfig, the cpu preset's otherwise)")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--rotations", nargs="*", type=float, default=[2.0, 5.0], metavar="DEGREES")
    parser.add_argument("--directions", type=int, default=4, help="random directions per rotation angle")
    parser.add_argument("--refit-steps", type=int, default=2000, help="env steps of the refit measurement (0: none)")
    parser.add_argument("--evaluate-steps", type=int, default=5000, help="env steps of policy evaluation")
    parser.add_argument("--pushes", nargs="*", type=float, default=[0.05, 0.2, 0.5])
    parser.add_argument("--probe-seeds", type=int, default=0,
                        help="probe the start from this many fine-tuning seeds' probe starts (0: not measured)")
    parser.add_argument("--reach-random", type=int, default=0,
                        help="skills in uniformly random directions for the reach measurement (0 and no angles: none)")
    parser.add_argument("--reach-angles", nargs="*", type=float, default=[], metavar="DEGREES",
                        help="angles z* is turned by for the reach measurement")
    parser.add_argument("--reach-directions", type=int, default=10, help="random directions per reach angle")
    parser.add_argument("--reach-episodes", type=int, default=2, help="episodes that screen each reach skill")
    parser.add_argument("--reach-recheck", type=int, default=5, help="best screened skills scored again, with z*")
    parser.add_argument("--reach-finetune", type=int, default=0, metavar="BUDGET",
                        help="fine-tune from the best rechecked skill (held) and from z*, this many env steps (0: not)")
    parser.add_argument("--reach-seeds", type=int, default=3, help="fine-tuning seeds of --reach-finetune")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="start_diagnosis.json")
    args = parser.parse_args(argv)
    if args.reach_finetune and not reach_wanted(args.reach_random, args.reach_angles, args.reach_directions):
        raise SystemExit("--reach-finetune fine-tunes the best skill of the reach measurement: "
                         "give it skills with --reach-random N or --reach-angles DEGREES")

    from forge.adapt import AdaptConfig
    from forge.adapt.reward_env import CandidateReward
    from forge.errors import ForgeError
    from forge.fields import parse_assignment
    from forge.io import atomic_write_json
    from forge.prior import SkillPrior
    from forge.rewards import RewardProgram
    from forge.tasks import get_task, load_task_file

    torch.set_num_threads(1)
    try:
        for path in args.task_files:
            load_task_file(path)
        task = get_task(args.task, **dict(parse_assignment(item) for item in args.task_options))
        if args.reward_file:
            source = Path(args.reward_file).read_text()
        elif args.reward:
            source = (task.starter_dir / f"{args.reward}.py").read_text()
        else:
            raise SystemExit("name the reward: --reward-file FILE or --reward STARTER")
        reward = CandidateReward(task, RewardProgram.from_source(source, task))
        config = AdaptConfig.from_preset("cpu", **dict(parse_assignment(item) for item in args.overrides))
        prior = SkillPrior.load(args.prior)
    except (ForgeError, OSError) as exc:
        raise SystemExit(str(exc)) from None
    result = diagnose(task, reward, prior, config, args.episodes, args.rotations, args.directions,
                      args.evaluate_steps, args.pushes, args.seed, args.refit_steps, args.probe_seeds,
                      {"random": args.reach_random, "angles": args.reach_angles, "directions": args.reach_directions,
                       "episodes": args.reach_episodes, "recheck": args.reach_recheck,
                       "finetune": args.reach_finetune, "seeds": args.reach_seeds})
    atomic_write_json(args.out, result)
    print_summary(result)
    return result


if __name__ == "__main__":
    main()
