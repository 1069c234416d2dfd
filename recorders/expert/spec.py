"""The expert's fixed facts, importable without torch: taps, dimensions, observation layout and scale,
checkpoint file names and the shipped checkpoint's location."""

from __future__ import annotations

from pathlib import Path

import numpy as np

LATENT_TAPS: tuple[int, ...] = (512, 256, 128)  # paper: d_z in {512, 256, 128}
HIDDEN_DIMS: tuple[int, ...] = LATENT_TAPS  # the actor's hidden widths, in order
OBS_DIM = 159  # 9 base + 50 x 3 obstacle clusters, paper App. "Observation Space"
ACTION_DIM = 2  # [a_L, a_R]
ACTIVATION = "elu"

OBS_LAYOUT: tuple[str, ...] = (
    "goal_x", "goal_y", "sin_bearing", "cos_bearing", "vel_x", "vel_y", "yaw_rate",
    "wheel_vel_left", "wheel_vel_right",
) + tuple(f"obstacle_{k}_{f}" for k in range(50) for f in ("x", "y", "dist"))


def default_obs_scale(obs_dim: int = OBS_DIM) -> np.ndarray:
    """Divisors bringing each observation index to roughly unit range (goal in m / 5, wheel rad/s / 20)."""
    scale = np.ones(obs_dim, np.float32)
    scale[0:2] = 5.0  # goal position, metres; the rooms are ~11 m across
    scale[4:6] = 0.5  # planar velocity, m/s
    scale[6] = 3.0  # yaw rate, rad/s
    scale[7:9] = 20.0  # wheel velocities, rad/s (actuator limit)
    return scale  # obstacle features are already divided by d_max = 5 m in the env


WEIGHTS_NAME = "model.safetensors"
CONFIG_NAME = "config.json"
DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "checkpoints" / "room_a"
