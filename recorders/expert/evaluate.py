"""Evaluate a state-based policy (the expert, or any ``(N, 159) -> (N, 2)`` function) in a room.

SR, SPL and collision rate per goal and overall, N deterministic episodes per goal. Episodes of all
goals run in lockstep over a list of envs (``recorders.runner.run_episodes``, the runner lcla-eval uses
too) so the policy is called once per step on a batch.

    lcla-expert-eval --checkpoint recorders/expert/checkpoints/room_a --env.room room_b
    python -m recorders.expert.evaluate --scripted true --episodes_per_goal 5
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lcla_data.cli import run_cli
from recorders.agents import StateAgent
from recorders.episodes import EpisodeJob
from recorders.metrics import summarise
from recorders.runner import run_episodes
from recorders.sim import load_room
from recorders.sim.config import EnvConfig
from recorders.sim.controllers import goal_seeking_policy

from .checkpoint_config import check_observation_env

logger = logging.getLogger(__name__)

PolicyFn = Callable[[np.ndarray], np.ndarray]


@dataclass
class EvalResult:
    room: str
    episodes_per_goal: int
    seed: int
    per_goal: dict[str, dict[str, float]] = field(default_factory=dict)
    overall: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "room": self.room,
            "episodes_per_goal": self.episodes_per_goal,
            "seed": self.seed,
            "overall": self.overall,
            "per_goal": self.per_goal,
        }

    def table(self) -> str:
        lines = [f"{'goal':<22} {'SR':>6} {'SPL':>6} {'coll':>6} {'timeout':>7}"]
        rows = [*self.per_goal.items(), ("OVERALL", self.overall)]
        for name, m in rows:
            lines.append(
                f"{name:<22} {m['success_rate']:6.3f} {m['spl']:6.3f} {m['collision_rate']:6.3f} "
                f"{m['timeout_rate']:7.3f}"
            )
        return "\n".join(lines)


scripted_policy = goal_seeking_policy  # the obstacle-blind baseline: turn toward the goal and drive


def eval_env_config(env: EnvConfig | str) -> EnvConfig:
    """An ``EnvConfig`` as given, or for a room name the default one without colour randomisation."""
    return EnvConfig(room=env, domain_randomization=False) if isinstance(env, str) else env


def evaluate_policy(
    policy: PolicyFn,
    env: EnvConfig | str = "room_a",
    episodes_per_goal: int = 30,
    seed: int = 10_000,
    goals: list[str] | None = None,
    max_parallel: int = 64,
    progress: bool = False,
) -> EvalResult:
    """Run ``episodes_per_goal`` episodes for each goal in ``env`` (a config, or a room name); episode i of
    goal g uses seed ``seed + i``.

    ``policy`` maps a float32 batch ``(N, obs_dim)`` to actions ``(N, 2)``. Seeds only move the start
    yaw noise (the start pose and goal point are fixed by the room spec), so results are reproducible.
    """

    env_config = eval_env_config(env)
    room = env_config.room
    goals = list(goals or load_room(room).goal_names)
    jobs = [EpisodeJob(goal=g, seed=seed + i, prompt="", index=i) for g in goals for i in range(episodes_per_goal)]
    records = run_episodes(StateAgent(policy, "expert"), jobs, env_config, max_parallel, progress=progress)
    results = {g: [r for r in records if r["goal"] == g] for g in goals}
    out = EvalResult(room=room, episodes_per_goal=episodes_per_goal, seed=seed)
    out.per_goal = {g: summarise(eps) for g, eps in results.items()}
    out.overall = summarise([e for eps in results.values() for e in eps])
    return out


def evaluate_rooms(
    policy: PolicyFn,
    env: EnvConfig,
    rooms: list[str],
    episodes_per_goal: int,
    seed: int = 10_000,
    progress: bool = False,
) -> dict[str, Any]:
    """``evaluate_policy`` in each of ``rooms`` (``env`` with its room replaced); the pooled overall metrics,
    per room, and every (room, goal) below SR 1 with its SR."""
    from dataclasses import replace

    from tqdm import tqdm

    per_room: dict[str, dict[str, Any]] = {}
    episodes: list[dict[str, float]] = []
    for room in tqdm(rooms, desc="rooms", unit="room", disable=not progress, mininterval=30.0):
        result = evaluate_policy(policy, replace(env, room=room), episodes_per_goal, seed)
        per_room[room] = {"overall": result.overall, "per_goal": result.per_goal}
        episodes += [{**m, "n": m["episodes"]} for m in result.per_goal.values()]
    total = sum(e["n"] for e in episodes)
    overall = {
        k: float(sum(e[k] * e["n"] for e in episodes) / total)
        for k in ("success_rate", "spl", "collision_rate", "timeout_rate")
    }
    failures = [
        {"room": r, "goal": g, "success_rate": m["success_rate"], "collision_rate": m["collision_rate"]}
        for r, res in per_room.items()
        for g, m in res["per_goal"].items()
        if m["success_rate"] < 1.0
    ]
    return {
        "rooms": len(rooms),
        "episodes": total,
        "episodes_per_goal": episodes_per_goal,
        "seed": seed,
        "start": env.start,
        "overall": overall,
        "failures": failures,
        "per_room": {r: res["overall"] for r, res in per_room.items()},
    }


@dataclass
class EvalConfig:
    """``lcla-expert-eval`` settings. Most often changed: ``checkpoint``, ``env.room``, ``episodes_per_goal``."""

    checkpoint: Path | None = None  # expert directory or shipped name: v5, room_a (v1) (None: the newest shipped)
    env: EnvConfig = field(default_factory=lambda: EnvConfig(domain_randomization=False))  # the room and its settings
    episodes_per_goal: int = 30  # deterministic episodes per goal (paper: 30)
    seed: int = 10_000  # episode i of every goal uses seed + i
    scripted: bool = False  # evaluate the obstacle-blind goal-seeking baseline instead of an expert
    procedural_rooms: int = 0  # > 0: evaluate procedural:<procedural_seed + i> for i < this instead of env.room
    procedural_seed: int = 1_000_000  # first held-out procedural seed (training uses seeds below 1_000_000)
    output: Path | None = None  # also write the result as JSON here
    progress: bool = True  # progress bar over episodes


def run_eval(cfg: EvalConfig) -> EvalResult | dict[str, Any]:
    """Evaluate the expert (or the scripted baseline) per ``cfg``, log the table, write the JSON."""
    import torch

    from .checkpoint import load_expert  # lazy: torch

    torch.set_num_threads(1)
    if cfg.scripted:
        policy = scripted_policy
    else:
        expert = load_expert(cfg.checkpoint)
        check_observation_env(expert, cfg.env)  # the env must give the observation the expert was trained on
        policy = expert.act
    if cfg.procedural_rooms > 0:
        rooms = [f"procedural:{cfg.procedural_seed + i}" for i in range(cfg.procedural_rooms)]
        summary = evaluate_rooms(policy, cfg.env, rooms, cfg.episodes_per_goal, cfg.seed, cfg.progress)
        logger.info(
            "%d procedural rooms (%s start), %d episodes: %s; %d (room, goal) pairs below SR 1: %s",
            len(rooms),
            cfg.env.start,
            summary["episodes"],
            summary["overall"],
            len(summary["failures"]),
            summary["failures"][:20],
        )
        if cfg.output:
            cfg.output.parent.mkdir(parents=True, exist_ok=True)
            cfg.output.write_text(json.dumps(summary, indent=2) + "\n")
        return summary
    result = evaluate_policy(policy, cfg.env, cfg.episodes_per_goal, cfg.seed, progress=cfg.progress)
    logger.info("%s, %d episodes per goal\n%s", cfg.env.room, cfg.episodes_per_goal, result.table())
    if cfg.output:
        cfg.output.parent.mkdir(parents=True, exist_ok=True)
        cfg.output.write_text(json.dumps(result.to_dict(), indent=2) + "\n")
        logger.info("wrote %s", cfg.output)
    return result


def main(argv: list[str] | None = None) -> None:
    run_cli("expert-eval", EvalConfig, run_eval, argv)


if __name__ == "__main__":
    main()
