"""One entry point for every learner: the evolution loop calls :func:`train_candidate` and never needs
to know whether FORGE fine-tuning or an SB3 SAC baseline ran."""

from __future__ import annotations

import logging
import time
import traceback
from typing import TYPE_CHECKING, Callable

import torch

from forge.adapt.candidate import LEARNERS, SF_LEARNER, CandidateResult
from forge.adapt.checkpoint import Checkpoint
from forge.adapt.config import AdaptConfig
from forge.device import resolve_device
from forge.adapt.reward_env import CandidateReward
from forge.errors import ForgeError
from forge.tasks import TaskSpec, evaluate

if TYPE_CHECKING:  # signatures only: the prior package imports torch and gymnasium
    from forge.prior.artifact import SkillPrior

log = logging.getLogger(__name__)


def _threads(config: AdaptConfig) -> None:
    if config.torch_threads:
        torch.set_num_threads(int(config.torch_threads))


def train_candidate(
    task: TaskSpec,
    reward_source: str,
    init: Checkpoint | None,
    budget: int,
    config: AdaptConfig,
    *,
    learner: str = SF_LEARNER,
    prior: "SkillPrior | None" = None,
    seed: int = 0,
    progress: Callable[[int], None] | None = None,
) -> CandidateResult:
    """Train one candidate reward for ``budget`` env steps and score it with the task fitness.

    ``learner="forge-sf"`` fine-tunes from ``init`` (a parent checkpoint) or, when ``init`` is None,
    from the prior's pi0/psi0; it needs ``prior``. ``learner="sb3-sac"`` trains SB3 SAC from scratch
    (``init`` None) or continues the parent's SAC weights. Anything the candidate's reward does wrong
    (rejected program, exception on a state, non-finite values) becomes a failed result, not an
    exception, so a run always goes on.
    """
    from forge.rewards import ComponentTracker, RewardError, RewardProgram

    if learner not in LEARNERS:
        raise ForgeError(f"unknown learner {learner!r}; choose one of {', '.join(LEARNERS)}")
    if learner == SF_LEARNER and prior is None:
        raise ForgeError("the FORGE learner needs a skill prior; pass --prior DIR (make one with `forge pretrain`)")
    _threads(config)
    device = resolve_device(config.device)
    start = time.perf_counter()
    try:
        program = RewardProgram.from_source(reward_source, task)
    except RewardError as exc:
        return CandidateResult.failure(f"reward rejected: {exc}", time.perf_counter() - start)
    tracker = ComponentTracker()
    reward = CandidateReward(task, program, tracker)
    steps_done = 0

    def counting(n: int) -> None:
        nonlocal steps_done
        steps_done += n
        if progress is not None:
            progress(n)

    try:
        if learner == SF_LEARNER:
            checkpoint, policy, metrics = _train_forge(task, reward, init, budget, config, prior, seed, device, counting)
        else:
            from forge.adapt.sac import sac_policy, train_sac

            model, checkpoint, metrics = train_sac(task, reward, init, budget, config, seed, device, counting)
            policy = sac_policy(model)
        scale = prior.actor.obs_scale.detach().cpu().numpy() if prior is not None else None
        result = evaluate(task, policy, config.eval_episodes, seed=config.eval_seed, pose_scale=scale,
                          hold_window=config.hold_window, hold_range=config.hold_range)
    except RewardError as exc:
        return CandidateResult.failure(
            f"reward failed during training: {exc}\n{exc.details}".strip(), time.perf_counter() - start, steps_done
        )
    except FloatingPointError as exc:
        return CandidateResult.failure(f"training diverged: {exc}", time.perf_counter() - start, steps_done)
    except ForgeError:
        raise
    except Exception as exc:  # a learner bug must not take the whole run down with it
        log.exception("candidate training failed")
        return CandidateResult.failure(
            f"training failed: {type(exc).__name__}: {exc}\n{traceback.format_exc()}", time.perf_counter() - start, steps_done
        )
    metrics["nonfinite_rewards"] = int(getattr(program, "nonfinite_count", 0))
    return CandidateResult(
        fitness=result.fitness,
        checkpoint=checkpoint,
        evaluation=result.to_dict(),
        metrics=metrics,
        component_stats=tracker.summary(),
        env_steps=budget,
        wall_time_s=time.perf_counter() - start,
    )


def _train_forge(task, reward, init, budget, config, prior, seed, device, progress):
    from forge.adapt.finetune import SFFineTuner
    from forge.adapt.sf_checkpoint import network_shapes, sf_checkpoint

    tuner = SFFineTuner(prior, task, reward, config, init=init, seed=seed, device=device)
    out = tuner.train(budget, progress)
    meta = {
        "task": task.name,
        "embodiment": task.embodiment,
        "env_steps": budget,
        "skill_r2": out.fit.r2,
        "networks": network_shapes(out.actor, out.sf),
    }
    return sf_checkpoint(out.actor, out.sf, out.fit, meta), tuner.policy(), out.metrics
