"""The reward, in one place: the paper's seven terms with their weights, and the two terms that training adds.

**The env's reward** (every evaluation's; App. "Reward Function"), per control step, with the weights and
thresholds of ``RewardConfig`` (``EnvConfig.reward``, ``--env.reward.*``; defaults in brackets):

| term | value |
|---|---|
| ``progress`` | ``lambda_prog (d_{t-1} - d_t)``, lambda_prog = ``progress_weight`` [15] |
| ``potential`` | ``-lambda_pot (1 - exp(-d_t / s)) s``, lambda_pot = ``potential_weight`` [2], |
| | s = ``potential_scale`` [5 m] |
| ``facing`` | ``lambda_face (exp(<h, g>) - 1)``, lambda_face = ``facing_weight`` [5] |
| ``forward`` | ``lambda_fwd abs(v_xy) max(0, <h, g>)``, lambda_fwd = ``forward_weight`` [0.5] |
| ``obstacle`` | ``lambda_obs clip((d_th - d_min) / d_th, 0, 1)``, lambda_obs = ``obstacle_weight`` [-3], |
| | d_th = ``obstacle_threshold`` [0.5 m] |
| ``boundary`` | ``lambda_bnd [robot outside the room's bounds]``, lambda_bnd = ``boundary_weight`` [-10] |
| ``success`` | ``lambda_succ [success]``, lambda_succ = ``success_weight`` [200] |

d_t is the distance to the (safe) goal, ``<h, g>`` = cos(bearing to the goal), v_xy the world-frame planar
velocity, d_min the distance to the nearest obstacle cluster that counts: clusters within
``obstacle_goal_exclusion`` (1.5 m) of the goal never count (``counted_near_goal``, fixed per episode), nor those
within ``obstacle_robot_exclusion`` (0.3 m) of the robot (``nearest_counted_obstacle``; inf when none counts:
no penalty). Every term is multiplied by ``EnvConfig.reward_scale``, the control period 2/60 s as Isaac Lab's
reward manager does (``EnvConfig.reward_scale_by_dt``). The env reports each in ``info["reward_<term>"]``
(``REWARD_KEYS``); the reward is their sum in ``REWARD_TERMS`` order.

**Training additions** (``lcla-train-expert``'s training envs only, ``TrainingReward``; the env and every
evaluation never add them; docs/expert.md "The training objective" says why):

| term | value |
|---|---|
| ``step_offset`` | ``-max_facing_reward`` every step, ``-lambda_face (e - 1)`` x the scale = -0.286 |
| | (``TrainConfig.subtract_max_facing``) |
| ``collision_penalty`` | ``-collision_penalty`` [200] on the step that ends in a hard collision |
| | (``TrainConfig.collision_penalty``) |

``TrainingReward`` reports them in ``info["reward_step_offset"]`` and ``info["reward_collision_penalty"]``
(``TRAINING_REWARD_KEYS``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

REWARD_TERMS = ("progress", "potential", "facing", "forward", "obstacle", "boundary", "success")
REWARD_KEYS = tuple(f"reward_{term}" for term in REWARD_TERMS)  # their names in ``info``
TRAINING_TERMS = ("step_offset", "collision_penalty")  # added by TrainingReward on training envs only
TRAINING_REWARD_KEYS = tuple(f"reward_{term}" for term in TRAINING_TERMS)  # their names in ``info``


@dataclass(frozen=True)
class RewardConfig:
    """Reward weights and thresholds, App. "Reward Function"."""

    progress_weight: float = 15.0  # lambda_prog
    potential_weight: float = 2.0  # lambda_pot; r_pot = -lambda_pot * (1 - exp(-d/5)) * 5
    potential_scale: float = 5.0  # the "/5" and "*5" in r_pot
    facing_weight: float = 5.0  # lambda_face; r_face = lambda_face * (exp(<h,g>) - 1)
    forward_weight: float = 0.5  # lambda_fwd; r_fwd = lambda_fwd * |v_xy| * max(0, <h,g>)
    obstacle_weight: float = -3.0  # lambda_obs
    obstacle_threshold: float = 0.5  # d_th (m)
    obstacle_goal_exclusion: float = 1.5  # obstacles within this of the goal are ignored (m)
    obstacle_robot_exclusion: float = 0.3  # obstacles within this of the robot are ignored (m)
    boundary_weight: float = -10.0  # lambda_bnd
    success_weight: float = 200.0  # lambda_succ


# ------------------------------------------------------------------------------------------ the env's reward
def counted_near_goal(clusters: np.ndarray, goal: np.ndarray, weights: RewardConfig) -> np.ndarray:
    """Which obstacle clusters (K, 2) the obstacle term may count in an episode to ``goal``: those at least
    ``obstacle_goal_exclusion`` from it. Fixed for the episode."""
    return np.linalg.norm(clusters - goal, axis=1) >= weights.obstacle_goal_exclusion


def nearest_counted_obstacle(cluster_distance: np.ndarray, counted: np.ndarray, weights: RewardConfig) -> float:
    """d_min: the distance to the nearest cluster that ``counted`` keeps and that is at least
    ``obstacle_robot_exclusion`` from the robot; inf when none counts."""
    counted = counted & (cluster_distance >= weights.obstacle_robot_exclusion)
    return float(np.minimum.reduce(cluster_distance, where=counted, initial=math.inf))


def reward_terms(
    weights: RewardConfig,
    scale: float,
    prev_distance: float,
    distance: float,
    bearing: float,
    speed: float,
    d_min: float,
    out_of_bounds: bool,
    success: bool,
) -> dict[str, float]:
    """The seven terms of one step, in ``REWARD_TERMS`` order (the table above), each times ``scale``."""
    w = weights
    facing = math.cos(bearing)  # <h, g>
    closeness = 1.0 - math.exp(-distance / w.potential_scale)
    proximity = (w.obstacle_threshold - d_min) / w.obstacle_threshold
    return {
        "progress": scale * w.progress_weight * (prev_distance - distance),
        "potential": scale * -w.potential_weight * closeness * w.potential_scale,
        "facing": scale * w.facing_weight * (math.exp(facing) - 1.0),
        "forward": scale * w.forward_weight * speed * max(0.0, facing),
        "obstacle": scale * w.obstacle_weight * min(max(proximity, 0.0), 1.0),
        "boundary": scale * w.boundary_weight * float(out_of_bounds),
        "success": scale * w.success_weight * float(success),
    }


# ------------------------------------------------------------------------------------------ training additions
def max_facing_reward(weights: RewardConfig, scale: float) -> float:
    """The facing term's largest value per step, ``lambda_face (e - 1)`` times ``scale``: the training
    addition ``step_offset`` subtracts it every step."""
    return weights.facing_weight * (math.e - 1.0) * scale


class TrainingReward(gym.Wrapper):
    """The training objective: the env's reward, minus ``step_offset`` every step, minus
    ``collision_penalty`` on the step that ends an episode in a hard collision. Both are logged in
    ``info`` (``TRAINING_REWARD_KEYS``); the env itself is untouched."""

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
