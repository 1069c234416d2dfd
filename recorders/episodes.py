"""One episode: its job, how it is played and how it ended.

``EpisodeRun`` is lcla's one episode loop: reset an env with the episode's seed and goal, step it, render its
camera after each step that does not end the episode, keep the final step's ``info``; ``outcome_name`` names how
it ended. The lockstep runner (``recorders.runner.run_episodes``: ``lcla-expert-eval``, ``lcla-eval``) holds one per
env slot and steps them together; ``lcla-record``'s rollouts (``recorders.rollout``) and the planner's
demonstrations (``recorders.expert.planner``) play their episodes one at a time with it.

The agents that act in episodes, and what they see (``Observation``), are ``recorders.agents``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class EpisodeJob:
    """One evaluation episode: goal, env seed (start pose and yaw noise) and the prompt the policy reads."""

    goal: str
    seed: int
    prompt: str
    index: int = 0  # the episode's number within its goal


OUTCOME_FIELDS = ("goal", "seed", "prompt", "episode_steps", "is_success", "collision", "timeout")


def outcome_name(info: Mapping[str, Any]) -> str:
    """How a finished episode ended, one of ``lcla_data.schema.OUTCOMES``: ``"success"``, else ``"collision"``,
    else ``"timeout"``, from its final ``info`` (or its record: the same keys, 0/1)."""
    if info.get("is_success"):
        return "success"
    return "collision" if info.get("collision") else "timeout"


def outcome(record: dict[str, Any]) -> tuple:
    """What must not depend on N: the job and how its episode ended. Path lengths are bit-identical too when
    every agent call has the same row count (``FixedRowsAgent``, ``lcla-eval --exact_batching``); otherwise the
    BLAS picks another kernel for a small GEMM than for a large one, actions differ by ~1e-8 and paths by up
    to a few %."""
    return tuple(record[k] for k in OUTCOME_FIELDS)


class EpisodeRun:
    """One episode of one env, stepped by whoever holds it: the lockstep runner (``recorders.runner.run_episodes``),
    the recorder and the planner's demonstrations share it.

    Built, it resets ``env`` with the episode's ``seed`` and ``goal`` (``mj_resetData`` and a reseeded generator, so
    the episode depends on them only; ``goal=None``: the env draws one from its generator); ``state`` is then the
    latest observation and ``image`` its camera frame (``render()``, when given: ``env.render`` or a shared
    ``EgoRenderer``'s draw of ``env``). ``step(action)`` steps the env, keeps the step's ``reward`` (the env's, or
    its wrapper's: the planner's demonstrations discount the training objective's) and returns whether the episode
    ended; a step that does not end it renders the next frame, and the one that does leaves ``info``, the final
    step's (``is_success``, ``collision``, ``timeout``, ``path_length``, ...: ``outcome_name``,
    ``recorders.metrics.episode_record``). ``timings``, when given, gains the seconds of each step under ``"step"``
    and of each frame after a step under ``"render"`` (``recorders.runner.PHASES``)."""

    def __init__(
        self,
        env: Any,
        seed: int,
        goal: str | None,
        render: Callable[[], np.ndarray] | None = None,
        timings: dict[str, float] | None = None,
    ):
        self.env, self._render, self._timings = env, render, timings
        self.state, self.reset_info = env.reset(seed=seed, options={"goal": goal})
        self.image = render() if render is not None else None
        self.reward = 0.0  # the latest step's
        self.info: dict[str, Any] | None = None  # the final step's, once the episode has ended

    @property
    def done(self) -> bool:
        return self.info is not None

    def step(self, action: np.ndarray) -> bool:
        """Step with ``action``; True when this step ended the episode (success, collision or timeout)."""
        clock, timings = time.perf_counter, self._timings
        t0 = clock()
        self.state, self.reward, terminated, truncated, info = self.env.step(action)
        t1 = clock()
        if timings is not None:
            timings["step"] += t1 - t0
        if terminated or truncated:
            self.info = info
            return True
        if self._render is not None:
            self.image = self._render()
            if timings is not None:
                timings["render"] += clock() - t1
        return False
