"""The MuJoCo object-navigation world: room specs, the robot, the env and its vector form.

Gymnasium ids (registered on import): ``lcla/ObjectNav-RoomA-v1``, ``lcla/ObjectNav-RoomB-v1`` (EnvConfig's
defaults, the newest expert's world) and ``lcla/ObjectNav-RoomA-v0``, ``lcla/ObjectNav-RoomB-v0`` (expert v1's
world, ``config.V0_WORLD``).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; must precede the first mujoco import
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

import logging  # noqa: E402

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402

from .config import (  # noqa: E402
    CAMERA_HEIGHT_OFFSETS,
    LIGHT_LEVELS,
    RENDER_PRESETS,
    V0_WORLD,
    EnvConfig,
)
from .env import ObjectNavEnv, observation_dim  # noqa: E402
from .reward import RewardConfig  # noqa: E402
from .room_spec import RoomSpec, RoomSpecError, available_rooms  # noqa: E402
from .rooms import load_room  # noqa: E402
from .spec_geometry import safe_goal  # noqa: E402

logger = logging.getLogger(__name__)


def _log_mujoco_warning(message: str) -> None:
    logger.warning("MuJoCo: %s", message.strip())


# MuJoCo's default warning handler appends to MUJOCO_LOG.TXT in the current directory (a repository
# checkout, usually); route its warnings (e.g. "Nan, Inf or huge value in QACC") to logging instead.
if mujoco.get_mju_user_warning() is None:
    mujoco.set_mju_user_warning(_log_mujoco_warning)

ENV_IDS = {"room_a": "lcla/ObjectNav-RoomA-v1", "room_b": "lcla/ObjectNav-RoomB-v1"}  # EnvConfig's defaults
V0_ENV_IDS = {"room_a": "lcla/ObjectNav-RoomA-v0", "room_b": "lcla/ObjectNav-RoomB-v0"}  # expert v1's world


def _register() -> None:
    for ids, world in ((ENV_IDS, {}), (V0_ENV_IDS, V0_WORLD)):
        for room, env_id in ids.items():
            if env_id not in gym.registry:
                gym.register(
                    id=env_id,
                    entry_point="recorders.sim.env:ObjectNavEnv",
                    kwargs={"room": room, **world},
                    disable_env_checker=True,
                )


_register()


def make_env(room: str | EnvConfig = "room_a", **kwargs) -> ObjectNavEnv:
    """One env for a room name or spec path, or for a whole ``EnvConfig``; keyword arguments are
    ``EnvConfig`` fields that override it."""
    if isinstance(room, EnvConfig):
        return ObjectNavEnv(config=room, **kwargs)
    return ObjectNavEnv(room=room, **kwargs)


__all__ = [
    "CAMERA_HEIGHT_OFFSETS",
    "ENV_IDS",
    "LIGHT_LEVELS",
    "RENDER_PRESETS",
    "V0_ENV_IDS",
    "V0_WORLD",
    "EnvConfig",
    "ObjectNavEnv",
    "RewardConfig",
    "RoomSpec",
    "RoomSpecError",
    "available_rooms",
    "load_room",
    "make_env",
    "observation_dim",
    "safe_goal",
]
