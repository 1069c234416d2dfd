"""The training objective of ``lcla-train-expert``: which training additions (``recorders.sim.reward``: the
reward's one definition, the paper's terms and the two training additions) a run's training envs get, from its
``TrainConfig`` (docs/expert.md, "The training objective"). The env and every evaluation keep the paper's reward;
only training envs are wrapped."""

from __future__ import annotations

import gymnasium as gym

from recorders.sim.reward import TrainingReward, max_facing_reward

from .train_config import TrainConfig


def wrap_training_reward(cfg: TrainConfig, env: gym.Env) -> gym.Env:
    """``env`` in ``TrainingReward`` with ``cfg``'s additions (``subtract_max_facing``, ``collision_penalty``), or
    ``env`` itself when both are off."""
    env_config = env.unwrapped.config
    offset = max_facing_reward(env_config.reward, env_config.reward_scale) if cfg.subtract_max_facing else 0.0
    return TrainingReward(env, offset, cfg.collision_penalty) if offset or cfg.collision_penalty else env
