"""Start poses: the spec's fixed start (the appendix) or a random collision-free, reachable one (the paper's
main text). Random positions are drawn uniformly inside the bounds and kept when the robot's centre is at
least ``start_clearance`` from every obstacle footprint and its exact geodesic distance
(``geodesic.py``) to the goal's success region is finite and at least ``start_min_goal_distance``."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .config import EnvConfig
from .geodesic import VisibilityGraph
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
            if np.linalg.norm(goal_position - position) - config.success_distance < config.start_min_goal_distance:
                continue  # the geodesic is never shorter than the straight line: skip the search
            length = geodesic.distance(position, goal_position, config.success_distance)
            if math.isfinite(length) and length >= config.start_min_goal_distance:
                return StartPose(position, v, goal_position, length)
    raise StartPoseError(
        f"{spec.source}: no random start for goal {goal!r} in {config.start_max_tries} tries with clearance >= "
        f"{config.start_clearance} m and geodesic distance >= {config.start_min_goal_distance} m to the success "
        "region; expected a room with free floor that far from the goal (lower EnvConfig.start_min_goal_distance)"
    )


def start_yaw(rng: np.random.Generator, position: np.ndarray, goal_position: np.ndarray, config: EnvConfig) -> float:
    """Yaw toward the goal plus U(-start_yaw_noise, start_yaw_noise), or uniform in (-pi, pi]."""
    if config.start_yaw == "uniform":
        return float(rng.uniform(-math.pi, math.pi))
    to_goal = goal_position - position
    return math.atan2(to_goal[1], to_goal[0]) + float(rng.uniform(-config.start_yaw_noise, config.start_yaw_noise))
