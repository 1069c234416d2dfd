"""Start poses: the spec's fixed start (the appendix) or a random collision-free, reachable one (the paper's
main text). Random positions are drawn uniformly inside the bounds and kept when the robot's centre is at
least ``start_clearance`` from every obstacle footprint and its exact geodesic distance
(``geodesic.py``) to the goal's success region is finite, at least ``start_min_goal_distance`` and at most
``start_max_path_fraction`` of ``reachable_distance`` (what the robot can drive in an episode at top speed),
so every random episode can be won in time."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .config import EnvConfig
from .geodesic import VisibilityGraph
from .mjcf import WHEEL_RADIUS
from .room_spec import RoomSpec

BATCH = 64  # candidates drawn per round (the clearance test is vectorised)


class StartPoseError(ValueError):
    """No random start satisfies the clearance and distance constraints for a goal."""


@dataclass(frozen=True)
class StartPose:
    position: np.ndarray  # (2,) world xy
    variant: int  # the goal's target point in use (the one closest to the start)
    goal_position: np.ndarray  # (2,) its safe goal
    shortest_path_length: float  # exact geodesic to the success region, m


def reachable_distance(config: EnvConfig) -> float:
    """The farthest the robot can drive in one episode, m: both wheels at top speed (an action of 1 times
    ``action_scale``, clamped at ``wheel_velocity_limit``) for ``episode_seconds``. Defaults: 20 rad/s x 0.0325 m
    = 0.65 m/s, x 15 s = 9.75 m (physics v1 measures 0.644 m/s, docs/world.md)."""
    return min(config.action_scale, config.wheel_velocity_limit) * WHEEL_RADIUS * config.episode_seconds


def max_start_distance(config: EnvConfig) -> float:
    """The longest geodesic a random start may have to the success region, m (inf without a cap)."""
    if config.start_max_path_fraction is None:
        return math.inf
    return config.start_max_path_fraction * reachable_distance(config)


def closest_variant(targets: np.ndarray, position: np.ndarray) -> int:
    return int(np.argmin(np.linalg.norm(targets - position, axis=1)))


def random_start(
    rng: np.random.Generator,
    spec: RoomSpec,
    goal: str,
    geodesic: VisibilityGraph,
    config: EnvConfig,
    goal_of: Callable[[np.ndarray], np.ndarray],
    variant: int | None = None,
) -> StartPose:
    """A seeded random start for ``goal``; ``goal_of`` maps a target point to its safe goal."""
    targets = np.asarray(spec.object(goal).targets, dtype=np.float64)
    longest = max_start_distance(config)
    if config.start_min_goal_distance > longest:
        raise StartPoseError(
            f"EnvConfig.start_min_goal_distance: {config.start_min_goal_distance} m is more than the longest random "
            f"start allows, start_max_path_fraction {config.start_max_path_fraction} x {reachable_distance(config):.2f}"
            f" m reachable in episode_seconds {config.episode_seconds} s = {longest:.2f} m; expected longer episodes, "
            "a smaller start_min_goal_distance or a larger start_max_path_fraction (None: no cap)"
        )
    x0, y0, x1, y1 = spec.bounds
    tried = 0
    while tried < config.start_max_tries:
        n = min(BATCH, config.start_max_tries - tried)
        tried += n
        candidates = rng.uniform((x0, y0), (x1, y1), size=(n, 2))
        clear = geodesic.clearance(candidates) >= config.start_clearance
        for position in candidates[clear]:
            v = closest_variant(targets, position) if variant is None else variant
            goal_position = goal_of(targets[v])
            straight = np.linalg.norm(goal_position - position) - config.success_distance
            if straight < config.start_min_goal_distance or straight > longest:
                continue  # the geodesic is never shorter than the straight line: skip the search
            length = geodesic.distance(position, goal_position, config.success_distance)
            if math.isfinite(length) and config.start_min_goal_distance <= length <= longest:
                return StartPose(position, v, goal_position, length)
    raise StartPoseError(
        f"{spec.source}: no random start for goal {goal!r} in {config.start_max_tries} tries with clearance >= "
        f"{config.start_clearance} m and geodesic distance in [{config.start_min_goal_distance}, {longest:.2f}] m to "
        "the success region; expected a room with free floor that far from the goal (lower "
        "EnvConfig.start_min_goal_distance, or raise start_max_path_fraction or episode_seconds)"
    )


def start_yaw(rng: np.random.Generator, position: np.ndarray, goal_position: np.ndarray, config: EnvConfig) -> float:
    """Yaw toward the goal plus U(-start_yaw_noise, start_yaw_noise), or uniform in (-pi, pi]."""
    if config.start_yaw == "uniform":
        return float(rng.uniform(-math.pi, math.pi))
    to_goal = goal_position - position
    return math.atan2(to_goal[1], to_goal[0]) + float(rng.uniform(-config.start_yaw_noise, config.start_yaw_noise))
