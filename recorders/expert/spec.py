"""The expert's fixed facts, importable without torch: taps, dimensions, observation layout and scale,
checkpoint file names and the shipped checkpoint's location."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lcla_data import schema

# The dataset schema is the single source of truth for the state layout and the latent taps.
LATENT_TAPS: tuple[int, ...] = schema.LATENT_DIMS  # paper: d_z in {512, 256, 128}
HIDDEN_DIMS: tuple[int, ...] = LATENT_TAPS  # the actor's hidden widths, in order
OBS_DIM = schema.STATE_DIM  # 9 base + 50 x 3 obstacle clusters, paper App. "Observation Space"
ACTION_DIM = schema.ACTION_DIM  # [a_L, a_R]
ACTIVATION = "elu"
OBS_LAYOUT: tuple[str, ...] = schema.STATE_NAMES

# The paper's reference numbers for the expert, quoted by lcla-expert-analysis and the card.
PAPER_ROOM_A = {"success_rate": 0.977, "spl": 0.977, "collision_rate": 0.023}  # PPO teacher, Room A
PAPER_LIPSCHITZ_MEAN = 0.16  # empirical Lipschitz constant of the heads, averaged over experts
PAPER_NOISE_SUCCESS_RATE = {"1": 1.0, "2": 0.88, "3": 0.755}  # SR with N(0, sigma^2 I) on z_256, by sigma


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
