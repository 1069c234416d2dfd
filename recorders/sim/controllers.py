"""Simple scripted controllers over the privileged observation (for demos and tests)."""

from __future__ import annotations

import math

import numpy as np


def heading_controller(obs: np.ndarray, forward: float = 0.5, gain: float = 0.8) -> np.ndarray:
    """Turn toward the goal bearing while driving forward; ignores obstacles."""
    bearing = math.atan2(float(obs[2]), float(obs[3]))
    turn = gain * bearing
    speed = forward * max(0.0, math.cos(bearing))  # turn in place when the goal is behind
    return np.clip([speed - turn, speed + turn], -1.0, 1.0).astype(np.float32)
