"""The episodes ``lcla-eval`` plays: the start protocols and every room's jobs (goal, env seed, prompt).

Episode i of goal g resets its env with seed ``seed + i`` and reads a prompt drawn from the room's prompt set with
``numpy.random.default_rng([seed, g, i])``: a job depends on nothing but (room, goal, i), so every policy, every
``num_envs`` and a resumed run (``models.eval.outputs``) play the same jobs.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, Literal

import numpy as np

from recorders.episodes import EpisodeJob
from recorders.prompts import room_prompt_set, sample_prompt
from recorders.sim import load_room
from recorders.sim.config import EnvConfig

Protocol = Literal["paper", "random"]
PROTOCOLS: dict[str, dict[str, Any]] = {
    "paper": {"start": "fixed", "start_yaw": "toward_goal"},  # App.: fixed start, yaw toward the goal +-0.5 rad
    "random": {"start": "random"},  # main text: "placed at a random pose" (clear, reachable, >= 2 m away)
}


def protocol_env(env: EnvConfig, room: str, protocol: str, **overrides: Any) -> EnvConfig:
    if protocol not in PROTOCOLS:
        raise ValueError(f"protocols: expected entries of {list(PROTOCOLS)}, found {protocol!r}")
    return replace(env, room=room, **PROTOCOLS[protocol], **overrides)


def make_jobs(
    room: str, episodes_per_goal: int, seed: int, goals: list[str] | None = None, max_goals: int | None = None
) -> list[EpisodeJob]:
    """Every goal x ``episodes_per_goal`` episode of ``room``, with seeds and prompts (see the module doc)."""
    spec = load_room(room)
    prompts = room_prompt_set(spec)
    jobs = []
    unknown = sorted(set(goals or []) - set(spec.goal_names))
    if unknown:
        raise ValueError(f"goals: {unknown} are not goals of {room}; expected some of {list(spec.goal_names)}")
    for g, goal in enumerate(spec.goal_names[:max_goals]):
        if goals and goal not in goals:
            continue
        for i in range(episodes_per_goal):
            rng = np.random.default_rng([seed, g, i])
            jobs.append(EpisodeJob(goal=goal, seed=seed + i, prompt=sample_prompt(prompts, goal, rng), index=i))
    return jobs
