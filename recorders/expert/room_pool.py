"""Training over many rooms: one gymnasium env that draws a room per episode from a fixed pool.

Every room keeps its own ``ObjectNavEnv`` (compiled model, occupancy, k-means, geodesic graph; built once),
so a reset only picks one. The observation and action spaces are the same 159-d / 2-d boxes in every
room, so PPO and the planner warm start see one env. Room B is never in a pool that trains
(``training_rooms`` refuses it).
"""

from __future__ import annotations

import logging
from typing import Any

import gymnasium as gym

from recorders.sim.config import EnvConfig

logger = logging.getLogger(__name__)

HELD_OUT_ROOMS = ("room_b",)  # zero-shot only: never trained on


def training_rooms(base_room: str, procedural_rooms: int, procedural_seed: int) -> list[str]:
    """``base_room`` plus ``procedural:<seed>`` for ``procedural_rooms`` consecutive seeds."""
    if base_room in HELD_OUT_ROOMS:
        raise ValueError(
            f"TrainConfig.env.room: {base_room!r} is held out (zero-shot evaluation only); expected "
            "room_a, a spec path or procedural:<seed>"
        )
    return [base_room] + [f"procedural:{procedural_seed + i}" for i in range(procedural_rooms)]


class RoomPoolEnv(gym.Env):
    """An env over ``rooms``: each reset draws a room uniformly (seeded by the env's generator) and resets
    it; ``step`` and ``render`` go to the current room. ``info["room"]`` names it."""

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, rooms: list[str], config: EnvConfig, wrap: Any = None):
        from recorders.sim import make_env

        if not rooms:
            raise ValueError("RoomPoolEnv: rooms is empty; expected at least one room name")
        self.rooms = list(rooms)
        self.envs = [(wrap or (lambda e: e))(make_env(config.with_overrides(room=r))) for r in self.rooms]
        self.observation_space = self.envs[0].observation_space
        self.action_space = self.envs[0].action_space
        self.current = 0

    @property
    def room_env(self) -> Any:
        """The current room's (wrapped) env."""
        return self.envs[self.current]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.current = int(self.np_random.integers(len(self.envs)))
        sub_seed = int(self.np_random.integers(2**31 - 1))
        obs, info = self.room_env.reset(seed=sub_seed, options=options)
        info["room"] = self.rooms[self.current]
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.room_env.step(action)
        info["room"] = self.rooms[self.current]
        return obs, reward, terminated, truncated, info

    def render(self):
        return self.room_env.render()

    def close(self):
        for env in self.envs:
            env.close()


def split_rooms(rooms: list[str], num_envs: int, base_envs: int) -> list[list[str]]:
    """Room lists for ``num_envs`` training envs: the first ``base_envs`` run ``rooms[0]`` (Room A) only, the
    others share the remaining rooms round-robin (every room in exactly one env)."""
    base, others = rooms[:1], rooms[1:]
    if not others:
        return [base for _ in range(num_envs)]
    base_envs = min(max(base_envs, 0), num_envs - 1)
    n = num_envs - base_envs
    split = [others[i::n] for i in range(n)]
    return [base for _ in range(base_envs)] + [s or base for s in split]
