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

Every field of the env's own ``EnvConfig`` is a flag under ``--env.sim``: ``--env.sim.light_level=low``,
``--env.sim.start=random``, ``--env.sim.image_size=[128,128]``, ``--env.sim.episode_seconds=5``,
``--env.sim.reward.success_weight=100``; ``--env.task`` is the room (lerobot's name for it; it sets ``sim.room``).
Colour randomisation is off by default here (``LeRobotEvalWorld``), as in every lcla evaluation.

A stock policy trained on an lcla recording (``models.stock_train``) runs as recorded: pass the recording's
camera size, e.g. ``--env.sim.image_size=[128,128]`` for the demo preset's 128 x 128.

Renamed flags (the fields copied from ``EnvConfig`` before it was nested): ``--env.image_height=H
--env.image_width=W`` -> ``--env.sim.image_size=[H,W]``, ``--env.episode_length=N`` (steps) ->
``--env.sim.episode_seconds=S`` (N / 30 Hz), ``--env.start`` -> ``--env.sim.start``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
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

    def __init__(self, config: EnvConfig | None = None, render_mode: str = "rgb_array", **overrides: Any):
        # config: the world (LclaNavEnvConfig.sim); overrides: EnvConfig fields over it (gym.make(GYM_ID, room=...))
        self.env = ObjectNavEnv(config=LeRobotEvalWorld() if config is None else config, **overrides)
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


@dataclass(frozen=True)
class LeRobotEvalWorld(EnvConfig):
    """The env's ``EnvConfig`` as ``lerobot-eval`` starts it: colour randomisation off, as in every lcla evaluation
    (``lcla-eval``). A subclass, not a ``default_factory``: draccus builds a nested config named on the command line
    (``--env.sim.light_level=low``) from its class's defaults, dropping the outer field's factory."""

    domain_randomization: bool = False  # re-draw non-goal object colours on every reset (off: evaluation)


@LeRobotEnvConfig.register_subclass(ENV_TYPE)
@dataclass
class LclaNavEnvConfig(LeRobotEnvConfig):
    """``--env.type=lcla_nav``. Most often changed: ``task`` (the room: room_a, room_b, a spec path or
    procedural:<seed>) and the world's fields under ``sim`` (``--env.sim.start``, ``--env.sim.image_size``,
    ``--env.sim.light_level``, ``--env.sim.camera_height_offset``, ...; docs/cli.md lists them under ``--env``)."""

    task: str | None = None  # the room, lerobot's name for it (sets sim.room; None: sim.room)
    fps: int = schema.FPS  # frames per second of lerobot-eval's videos (the control rate, 30 Hz)
    sim: LeRobotEvalWorld = field(default_factory=LeRobotEvalWorld)  # the world: every EnvConfig field, --env.sim.*
    features: dict[str, PolicyFeature] = field(default_factory=dict)  # set from sim.image_size (__post_init__)
    features_map: dict[str, str] = field(  # env observation key -> lerobot feature key
        default_factory=lambda: {
            "action": schema.ACTION,
            f"pixels/{schema.DEFAULT_CAMERA}": schema.image_key(),
            "environment_state": schema.STATE,
            "agent_pos": schema.ROBOT_STATE,  # lerobot's preprocess_observation maps agent_pos to observation.state
        }
    )

    def __post_init__(self) -> None:
        if self.task is None:
            self.task = self.sim.room
        elif self.sim.room not in (self.task, EnvConfig.room):
            raise ValueError(
                f"env.task: {self.task!r} and env.sim.room: {self.sim.room!r} name two rooms; expected one "
                "(--env.task is the room)"
            )
        self.sim = replace(self.sim, room=self.task)
        self.sim.validate()
        height, width = self.sim.image_size
        self.features = {
            "action": PolicyFeature(type=FeatureType.ACTION, shape=(schema.ACTION_DIM,)),
            f"pixels/{schema.DEFAULT_CAMERA}": PolicyFeature(type=FeatureType.VISUAL, shape=(height, width, 3)),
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
        return {"config": self.sim, "max_episode_steps": self.sim.max_episode_steps}


if GYM_ID not in gym.registry:
    gym.register(id=GYM_ID, entry_point=f"{__name__}:LeRobotNavEnv", disable_env_checker=True)
