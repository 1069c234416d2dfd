"""The expert's fixed facts, importable without torch: taps, dimensions, observation layout and scale,
checkpoint file names and the shipped checkpoints' location (``checkpoint_dir`` resolves a shipped name)."""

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
# Main table ("Task performance and computational efficiency"): per method, Room A / Room B SR, SPL and
# collision rate (fractions), parameters (M) and per-step inference (ms, RTX 4090 with IsaacSim running).
# The privileged PPO is evaluated in Room A only (None: not reported).
PAPER_MAIN_TABLE: dict[str, dict] = {
    "expert": {
        "label": "Privileged PPO (Upper Bound)",
        "params_m": 0.49,
        "inference_ms": 5.00,
        "room_a": {"success_rate": 0.977, "spl": 0.977, "collision_rate": 0.023},
        "room_b": None,
    },
    "lcbc": {
        "label": "LCBC",
        "params_m": 13.7,
        "inference_ms": 75.41,
        "room_a": {"success_rate": 0.601, "spl": 0.591, "collision_rate": 0.397},
        "room_b": {"success_rate": 0.493, "spl": 0.491, "collision_rate": 0.450},
    },
    "pela": {
        "label": "PELA",
        "params_m": 1.2,
        "inference_ms": 69.06,
        "room_a": {"success_rate": 0.625, "spl": 0.616, "collision_rate": 0.375},
        "room_b": {"success_rate": 0.576, "spl": 0.576, "collision_rate": 0.409},
    },
    "lclaa": {
        "label": "LCLA",
        "params_m": 13.0,
        "inference_ms": 74.24,
        "room_a": {"success_rate": 0.904, "spl": 0.903, "collision_rate": 0.096},
        "room_b": {"success_rate": 0.805, "spl": 0.804, "collision_rate": 0.155},
    },
}
PAPER_ROOM_A = PAPER_MAIN_TABLE["expert"]["room_a"]  # PPO teacher, Room A
# LCLAA in Room B by latent width d_z (table "Effect of latent dimensionality").
PAPER_LATENT_DIM_ROOM_B = {
    128: {"success_rate": 0.470, "spl": 0.465},
    256: {"success_rate": 0.805, "spl": 0.804},
    512: {"success_rate": 0.461, "spl": 0.461},
}
# LCLA in Room B by backbone and condition (table "Backbone-dependent robustness"): SR, SPL.
PAPER_ROBUSTNESS_ROOM_B: dict[str, dict[str, tuple[float, float]]] = {
    "clip": {
        "default": (0.625, 0.625),
        "very_low": (0.538, 0.537),
        "low": (0.639, 0.638),
        "high": (0.596, 0.596),
        "very_high": (0.613, 0.613),
        "camera_-0.2": (0.564, 0.564),
        "camera_+0.2": (0.574, 0.572),
    },
    "siglip": {
        "default": (0.771, 0.765),
        "very_low": (0.646, 0.643),
        "low": (0.713, 0.707),
        "high": (0.719, 0.716),
        "very_high": (0.750, 0.746),
        "camera_-0.2": (0.654, 0.651),
        "camera_+0.2": (0.724, 0.720),
    },
    "siglip2": {
        "default": (0.805, 0.804),
        "very_low": (0.709, 0.7044),
        "low": (0.785, 0.7835),
        "high": (0.848, 0.845),
        "very_high": (0.814, 0.8136),
        "camera_-0.2": (0.797, 0.795),
        "camera_+0.2": (0.822, 0.822),
    },
}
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
SHIPPED_CHECKPOINTS = Path(__file__).resolve().parent / "checkpoints"  # one folder per shipped expert
SHIPPED_ALIASES = {"v1": "room_a"}  # expert v1 ships as checkpoints/room_a
DEFAULT_CHECKPOINT = SHIPPED_CHECKPOINTS / "v5"  # the newest shipped expert; v1 stays loadable by name or path


def shipped_names() -> list[str]:
    """The names ``checkpoint_dir`` resolves to a shipped expert: the folders of ``SHIPPED_CHECKPOINTS`` and aliases."""
    return sorted([p.name for p in SHIPPED_CHECKPOINTS.iterdir() if p.is_dir()] + list(SHIPPED_ALIASES))


def checkpoint_dir(name_or_path: str | Path | None) -> Path:
    """The expert directory ``name_or_path`` names: ``None`` is ``DEFAULT_CHECKPOINT``; a bare name that is no path
    here but a shipped expert's (``v5``, ``room_a`` or ``v1``) is its folder; anything else is the path."""
    if name_or_path is None:
        return DEFAULT_CHECKPOINT
    path = Path(name_or_path)
    name = SHIPPED_ALIASES.get(str(name_or_path), str(name_or_path))
    if not path.exists() and len(path.parts) == 1 and (SHIPPED_CHECKPOINTS / name).is_dir():
        return SHIPPED_CHECKPOINTS / name
    return path
