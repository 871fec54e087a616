"""Stable-Baselines3 SAC learners for the baselines: REvolve-auto (from scratch) and inherit-only
(continue the parent's SAC weights). The reward program reaches SAC through a Gymnasium wrapper."""

from __future__ import annotations

import logging
import time
from typing import Any, Callable

import numpy as np
import torch

from forge.adapt.candidate import SAC_LEARNER
from forge.adapt.checkpoint import Checkpoint
from forge.adapt.config import AdaptConfig
from forge.adapt.reward_env import CandidateReward, CandidateRewardWrapper
from forge.errors import ForgeError
from forge.tasks import TaskSpec

log = logging.getLogger(__name__)
SAC_KIND = SAC_LEARNER  # a checkpoint names the learner that can resume it


OFF_POLICY_ALGORITHMS = ("sac", "crossq")
"""From-scratch learners: SB3 SAC (the paper's REvolve-auto baseline, at its settings) and sb3-contrib's
CrossQ (batch-renormalised critics without target networks, built for sample efficiency at one
update per env step), the strongest cheap peer a user with a reward in hand would pick; CrossQ runs
at its library defaults (critic 2x1024, lr 1e-3, 100 random steps)."""


def make_sac(env, config: AdaptConfig, seed: int, device: str, learning_starts: int, algorithm: str = "sac"):
    from stable_baselines3 import SAC
    from stable_baselines3.common.logger import Logger

    if algorithm not in OFF_POLICY_ALGORITHMS:
        raise ForgeError(f"unknown from-scratch learner {algorithm!r}; choose one of {', '.join(OFF_POLICY_ALGORITHMS)}")
    if algorithm == "crossq":
        from sb3_contrib import CrossQ

        model = CrossQ("MlpPolicy", env, gamma=config.sac_gamma, seed=seed, device=device, verbose=0)
        model.set_logger(Logger(folder=None, output_formats=[]))
        return model
    model = SAC(
        "MlpPolicy",
        env,
        learning_rate=config.sac_lr,
        batch_size=config.sac_batch_size,
        gamma=config.sac_gamma,
        tau=config.sac_tau,
        learning_starts=learning_starts,
        policy_kwargs={"net_arch": [config.sac_hidden, config.sac_hidden]},
        seed=seed,
        device=device,
        verbose=0,
    )
    # SB3's default logger makes a fresh folder under /tmp on every learn(); FORGE logs its own metrics
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def sac_checkpoint(model, task: TaskSpec, config: AdaptConfig, env_steps: int) -> Checkpoint:
    tensors = {f"policy.{k}": v for k, v in model.policy.state_dict().items()}
    tensors["log_ent_coef"] = model.log_ent_coef
    meta = {"task": task.name, "obs_dim": task.obs_dim, "act_dim": task.act_dim, "hidden": config.sac_hidden, "env_steps": env_steps}
    return Checkpoint.of(SAC_KIND, tensors, meta)


def load_sac_weights(model, checkpoint: Checkpoint) -> None:
    if checkpoint.kind != SAC_KIND:
        raise ForgeError(f"inherit-only continues SB3 SAC checkpoints, but the parent checkpoint is {checkpoint.kind!r}")
    state = {k[len("policy."):]: v for k, v in checkpoint.tensors.items() if k.startswith("policy.")}
    model.policy.load_state_dict(state)
    with torch.no_grad():
        model.log_ent_coef.copy_(checkpoint.tensors["log_ent_coef"].to(model.log_ent_coef.device))


def train_sac(
    task: TaskSpec,
    reward: CandidateReward,
    init: Checkpoint | None,
    budget: int,
    config: AdaptConfig,
    seed: int,
    device: str,
    progress: Callable[[int], None] | None = None,
    on_model: Callable[[Any], None] | None = None,
    algorithm: str = "sac",
) -> tuple[Any, Checkpoint, dict[str, Any]]:
    """Train SB3 SAC (or, with ``algorithm="crossq"``, CrossQ) under the candidate reward for
    ``budget`` env steps, logging in chunks.

    ``on_model`` receives the SB3 model before learning starts, so a caller that evaluates the
    policy during training (learning curves) can reach it from its ``progress`` callback.
    """
    from stable_baselines3.common.callbacks import BaseCallback

    env = CandidateRewardWrapper(task.make_env(), reward)
    # From scratch SAC warms up on random actions; an inherited policy acts from the first step.
    learning_starts = min(config.sac_learning_starts, budget // 5) if init is None else 0
    model = make_sac(env, config, seed, device, learning_starts, algorithm)
    if init is not None:
        load_sac_weights(model, init)
    if on_model is not None:
        on_model(model)

    chunks: list[dict[str, Any]] = []

    class ChunkLogger(BaseCallback):
        def __init__(self):
            super().__init__()
            self.start = time.perf_counter()
            self.episode_returns: list[float] = []
            self.running = 0.0
            self.losses: dict[str, float] = {}

        def _on_step(self) -> bool:
            # SB3 records its losses in the logger after each gradient step and clears them when it dumps
            # a log line, so the latest values are kept here and reported with each chunk
            for key, value in self.model.logger.name_to_value.items():
                if key.startswith("train/"):
                    self.losses[key.removeprefix("train/")] = float(value)
            self.running += float(self.locals["rewards"][0])
            if self.locals["dones"][0]:
                self.episode_returns.append(self.running)
                self.running = 0.0
            if self.num_timesteps % config.sac_chunk == 0 or self.num_timesteps == budget:
                chunks.append({
                    "env_steps": self.num_timesteps,
                    "mean_episode_return": float(np.mean(self.episode_returns)) if self.episode_returns else None,
                    "episodes": len(self.episode_returns),
                    "wall_time_s": time.perf_counter() - self.start,
                    **{k: self.losses[k] for k in ("actor_loss", "critic_loss", "ent_coef") if k in self.losses},
                })
                self.episode_returns = []
            if progress is not None:
                progress(1)
            return True

    model.learn(total_timesteps=budget, callback=ChunkLogger(), progress_bar=False)
    env.close()
    metrics = {"learner": SAC_KIND if algorithm == "sac" else algorithm, "chunks": chunks,
               "learning_starts": model.learning_starts}
    return model, sac_checkpoint(model, task, config, budget), metrics


def sac_policy(model) -> Callable[[np.ndarray], np.ndarray]:
    return lambda obs: model.predict(obs, deterministic=True)[0]


def sac_policy_from_checkpoint(task: TaskSpec, checkpoint: Checkpoint, device: str = "cpu") -> Callable[[np.ndarray], np.ndarray]:
    env = task.make_env()
    model = make_sac(env, AdaptConfig(sac_hidden=int(checkpoint.meta.get("hidden", 256))), seed=0, device=device, learning_starts=0)
    load_sac_weights(model, checkpoint)
    env.close()
    return sac_policy(model)
