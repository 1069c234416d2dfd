"""The scripted heading controller over the differential drive (one implementation for demos, the
goal-seeking evaluation baseline, the planner that warm-starts PPO, and tests)."""

from __future__ import annotations

import numpy as np


def wrap_angle(angle: np.ndarray | float) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(angle, np.float64) + np.pi) % (2 * np.pi) - np.pi


def steer(bearing: np.ndarray | float, forward: float = 0.5, gain: float = 0.8, slow_turns: float = 0.0) -> np.ndarray:
    """Wheel commands ``[a_L, a_R]`` in [-1, 1] that turn toward ``bearing`` (rad, target direction in
    the body frame, left positive) while driving: ``speed = forward * max(0, cos bearing) ** slow_turns``
    (0: constant speed; 1 or 2: slower in turns, turning in place when the target is behind),
    ``a = clip(speed -/+ gain * bearing)``. Broadcasts over a batch of bearings: ``(..., 2)``."""
    bearing = np.asarray(bearing, np.float64)
    speed = forward * np.maximum(0.0, np.cos(bearing)) ** slow_turns
    turn = gain * bearing
    wheels = np.empty((*bearing.shape, 2))  # [speed - turn, speed + turn] clipped: np.clip's result, fewer calls
    np.subtract(speed, turn, out=wheels[..., 0])
    np.add(speed, turn, out=wheels[..., 1])
    return np.minimum(np.maximum(wheels, -1.0, out=wheels), 1.0, out=wheels).astype(np.float32)


def goal_bearing(obs: np.ndarray) -> np.ndarray:
    """The goal's bearing in the body frame from the privileged observation (``sin``, ``cos`` at 2, 3)."""
    obs = np.asarray(obs, np.float64)
    return np.arctan2(obs[..., 2], obs[..., 3])


def heading_controller(obs: np.ndarray, forward: float = 0.5, gain: float = 0.8) -> np.ndarray:
    """Turn toward the goal while driving forward, slower in turns; ignores obstacles."""
    return steer(goal_bearing(obs), forward, gain, slow_turns=1.0)


def goal_seeking_policy(obs: np.ndarray) -> np.ndarray:
    """The evaluation baseline on a batch ``(N, 159) -> (N, 2)``: constant speed, turn toward the goal."""
    return steer(goal_bearing(obs))
