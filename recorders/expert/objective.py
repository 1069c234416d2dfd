"""The training objective of ``lcla-train-expert``: the env's reward reshaped for PPO and for the planner's
warm-start returns (docs/expert.md, "The training objective"). The env and every evaluation keep the
paper's reward; only training envs are wrapped."""

from __future__ import annotations

import math

import gymnasium as gym

from .train_config import TrainConfig


class TrainingReward(gym.Wrapper):
    """The training objective: the env's reward, minus ``step_offset`` every step, minus
    ``collision_penalty`` on the step that ends an episode in a hard collision. Both are logged in
    ``info`` (``reward_step_offset``, ``reward_collision_penalty``); the env itself is untouched."""

    def __init__(self, env: gym.Env, step_offset: float, collision_penalty: float):
        super().__init__(env)
        self.step_offset, self.collision_penalty = float(step_offset), float(collision_penalty)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        reward -= self.step_offset
        info["reward_step_offset"] = -self.step_offset
        if info.get("collision"):
            reward -= self.collision_penalty
            info["reward_collision_penalty"] = -self.collision_penalty
        return obs, reward, terminated, truncated, info


def max_facing_reward(env_config) -> float:
    """The facing term's largest value per step, ``lambda_face (e - 1)`` (times dt if the env scales)."""
    r = env_config.reward
    return r.facing_weight * (math.e - 1.0) * (env_config.control_dt if env_config.reward_scale_by_dt else 1.0)


def wrap_training_reward(cfg: TrainConfig, env: gym.Env) -> gym.Env:
    offset = max_facing_reward(env.unwrapped.config) if cfg.subtract_max_facing else 0.0
    return TrainingReward(env, offset, cfg.collision_penalty) if offset or cfg.collision_penalty else env
