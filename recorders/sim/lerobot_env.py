"""The world as a LeRobot env: ``lerobot-eval --env.type=lcla_nav --env.task=<room> --policy.path=<checkpoint>``.

``LclaNavEnvConfig`` (type ``lcla_nav``) is a ``lerobot.envs.configs.EnvConfig``; importing this module registers
it with lerobot and the gym id ``lcla/LeRobotNav-v0`` with gymnasium. The ``lerobot_policy_lcla`` shim
imports it, so lerobot's CLIs find it with no flag.

What lerobot 0.6.1 reads from the env (``LeRobotNavEnv``): observations ``pixels`` (camera name -> H x W x 3
uint8, mapped to ``observation.images.<cam>``), ``environment_state`` (the 159-d privileged state, mapped
to ``observation.environment_state``) and ``agent_pos`` (the robot's 4-d proprioception, mapped to
``observation.state``: what stock LeRobot policies such as ACT and diffusion read); the language from
``task_description`` (and ``task``), drawn per episode from the room's prompt set with the reset seed;
success from ``info["is_success"]``; ``max_episode_steps`` through ``gym.make``; ``render()`` returning the
RGB camera frame.

A stock policy trained on an lcla recording (``models.stock_train``) runs as recorded: pass the recording's
camera size, e.g. ``--env.image_height=128 --env.image_width=128`` for the demo preset's 128 x 128.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig as LeRobotEnvConfig

from lcla_data import schema
from recorders.prompts import room_prompt_set, sample_prompt

from .config import EnvConfig
from .env import ObjectNavEnv

GYM_ID = "lcla/LeRobotNav-v0"
ENV_TYPE = "lcla_nav"


class LeRobotNavEnv(gym.Env):
    """``ObjectNavEnv`` with LeRobot's observation layout and a language instruction per episode."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": schema.FPS}

    def __init__(
        self,
        room: str = "room_a",
        image_size: tuple[int, int] = (224, 224),
        start: str = "fixed",
        episode_seconds: float | None = None,
        domain_randomization: bool = False,
        render_mode: str = "rgb_array",
    ):
        overrides: dict[str, Any] = {
            "room": room,
            "image_size": tuple(image_size),
            "start": start,
            "domain_randomization": domain_randomization,
        }
        if episode_seconds is not None:
            overrides["episode_seconds"] = episode_seconds
        self.env = ObjectNavEnv(config=EnvConfig(**overrides))
        self.render_mode = render_mode
        self.prompts = room_prompt_set(self.env.spec_room)
        h, w = self.env.config.image_size
        self.observation_space = gym.spaces.Dict(
            {
                "pixels": gym.spaces.Dict({schema.DEFAULT_CAMERA: gym.spaces.Box(0, 255, (h, w, 3), np.uint8)}),
                "environment_state": self.env.observation_space,
                "agent_pos": gym.spaces.Box(-np.inf, np.inf, (len(schema.ROBOT_STATE_NAMES),), np.float32),
            }
        )
        self.action_space = self.env.action_space
        self.task_description = ""
        self.task = ""
        self._success = False

    def _obs(self, state: np.ndarray) -> dict[str, Any]:
        return {
            "pixels": {schema.DEFAULT_CAMERA: self.env.render()},
            "environment_state": state,
            "agent_pos": self.env.proprioception(),
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        # lerobot-eval passes its own bookkeeping options (``lerobot_new_rollout``); the world takes its own.
        options = {k: v for k, v in (options or {}).items() if not k.startswith("lerobot_")}
        state, info = self.env.reset(seed=seed, options=options)
        rng = np.random.default_rng(seed)
        self.task_description = self.task = sample_prompt(self.prompts, info["goal"], rng)
        self._success = False
        return self._obs(state), {**info, "is_success": False, "task": self.task}

    def step(self, action):
        state, reward, terminated, truncated, info = self.env.step(action)
        self._success = bool(info.get("is_success", False))
        return self._obs(state), reward, terminated, truncated, {**info, "is_success": self._success}

    def render(self):
        return self.env.render()

    def close(self):
        self.env.close()


@LeRobotEnvConfig.register_subclass(ENV_TYPE)
@dataclass
class LclaNavEnvConfig(LeRobotEnvConfig):
    """``--env.type=lcla_nav``: ``task`` is the room (room_a, room_b, a spec path or procedural:<seed>)."""

    task: str | None = "room_a"
    fps: int = schema.FPS
    episode_length: int = 450  # control steps before truncation (15 s at 30 Hz, the paper's cap)
    image_height: int = 224  # camera frame height (the recording's)
    image_width: int = 224  # camera frame width
    start: str = "fixed"  # fixed (the appendix) or random (the main text)
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(
        default_factory=lambda: {
            "action": schema.ACTION,
            f"pixels/{schema.DEFAULT_CAMERA}": schema.image_key(),
            "environment_state": schema.STATE,
            "agent_pos": schema.ROBOT_STATE,  # lerobot's preprocess_observation maps agent_pos to observation.state
        }
    )

    def __post_init__(self) -> None:
        self.features = {
            "action": PolicyFeature(type=FeatureType.ACTION, shape=(schema.ACTION_DIM,)),
            f"pixels/{schema.DEFAULT_CAMERA}": PolicyFeature(
                type=FeatureType.VISUAL, shape=(self.image_height, self.image_width, 3)
            ),
            "environment_state": PolicyFeature(type=FeatureType.ENV, shape=(schema.STATE_DIM,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(len(schema.ROBOT_STATE_NAMES),)),
        }

    @property
    def package_name(self) -> str:
        return __name__

    @property
    def gym_id(self) -> str:
        return GYM_ID

    @property
    def gym_kwargs(self) -> dict:
        return {
            "room": self.task,
            "image_size": (self.image_height, self.image_width),
            "start": self.start,
            "episode_seconds": self.episode_length / self.fps,
            "max_episode_steps": self.episode_length,
        }


if GYM_ID not in gym.registry:
    gym.register(id=GYM_ID, entry_point=f"{__name__}:LeRobotNavEnv", disable_env_checker=True)
