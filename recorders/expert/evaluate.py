"""Evaluate a state-based policy (the expert, or any ``(N, 159) -> (N, 2)`` function) in a room.

SR, SPL and collision rate per goal and overall, N deterministic episodes per goal. Episodes of all
goals run in lockstep over a list of envs so the policy is called once per step on a batch.

    python -m recorders.expert.evaluate --checkpoint recorders/expert/checkpoints/room_a --room room_b
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

PolicyFn = Callable[[np.ndarray], np.ndarray]


@dataclass
class EvalResult:
    room: str
    episodes_per_goal: int
    seed: int
    per_goal: dict[str, dict[str, float]] = field(default_factory=dict)
    overall: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"room": self.room, "episodes_per_goal": self.episodes_per_goal, "seed": self.seed,
                "overall": self.overall, "per_goal": self.per_goal}

    def table(self) -> str:
        lines = [f"{'goal':<22} {'SR':>6} {'SPL':>6} {'coll':>6} {'timeout':>7}"]
        rows = [*self.per_goal.items(), ("OVERALL", self.overall)]
        for name, m in rows:
            lines.append(f"{name:<22} {m['success_rate']:6.3f} {m['spl']:6.3f} {m['collision_rate']:6.3f} "
                         f"{m['timeout_rate']:7.3f}")
        return "\n".join(lines)


def _summarise(episodes: list[dict[str, float]]) -> dict[str, float]:
    def mean(key: str) -> float:
        return float(np.mean([e[key] for e in episodes])) if episodes else float("nan")
    return {"success_rate": mean("is_success"), "spl": mean("spl"), "collision_rate": mean("collision"),
            "timeout_rate": mean("timeout"), "mean_steps": mean("episode_steps"), "episodes": len(episodes)}


def scripted_policy(obs: np.ndarray) -> np.ndarray:
    """The goal-seeking baseline: turn toward the goal and drive (ignores obstacles)."""
    beta = np.arctan2(obs[:, 2], obs[:, 3])
    return np.clip(np.stack([0.5 - 0.8 * beta, 0.5 + 0.8 * beta], axis=1), -1.0, 1.0)


def evaluate_policy(
    policy: PolicyFn,
    room: str = "room_a",
    episodes_per_goal: int = 30,
    seed: int = 10_000,
    goals: list[str] | None = None,
    max_parallel: int = 64,
    env_overrides: dict[str, Any] | None = None,
    progress: bool = False,
) -> EvalResult:
    """Run ``episodes_per_goal`` episodes for each goal; episode i of goal g uses seed ``seed + i``.

    ``policy`` maps a float32 batch ``(N, obs_dim)`` to actions ``(N, 2)``. Seeds only move the start
    yaw noise (the start pose and goal point are fixed by the room spec), so results are reproducible.
    """
    from recorders.sim import make_env

    overrides = {"domain_randomization": False, **(env_overrides or {})}
    probe = make_env(room, **overrides)
    goals = list(goals or probe.spec_room.goal_names)
    jobs = [(g, i) for g in goals for i in range(episodes_per_goal)]
    envs = [probe] + [make_env(room, **overrides) for _ in range(min(max_parallel, len(jobs)) - 1)]
    results: dict[str, list[dict[str, float]]] = {g: [] for g in goals}
    bar = None
    if progress:
        import sys

        from tqdm import tqdm
        bar = tqdm(total=len(jobs), desc=f"eval {room}", unit="ep", mininterval=0.5 if sys.stderr.isatty() else 30)

    queue = list(reversed(jobs))
    active: list[tuple[int, str]] = []  # (env index, goal)
    obs = np.zeros((len(envs), probe.observation_space.shape[0]), np.float32)

    def launch(k: int) -> None:
        goal, i = queue.pop()
        obs[k], _ = envs[k].reset(seed=seed + i, options={"goal": goal})
        active.append((k, goal))

    for k in range(len(envs)):
        if queue:
            launch(k)
    while active:
        idx = np.array([k for k, _ in active])
        actions = np.asarray(policy(obs[idx]), np.float32)
        still: list[tuple[int, str]] = []
        freed: list[int] = []
        for row, (k, goal) in enumerate(active):
            o, _, term, trunc, info = envs[k].step(actions[row])
            obs[k] = o
            if term or trunc:
                results[goal].append({key: float(info[key]) for key in
                                      ("is_success", "spl", "collision", "timeout", "episode_steps")})
                freed.append(k)
                if bar is not None:
                    bar.update(1)
            else:
                still.append((k, goal))
        active = still
        for k in freed:
            if queue:
                launch(k)
    if bar is not None:
        bar.close()
    for env in envs:
        env.close()
    out = EvalResult(room=room, episodes_per_goal=episodes_per_goal, seed=seed)
    out.per_goal = {g: _summarise(eps) for g, eps in results.items()}
    out.overall = _summarise([e for eps in results.values() for e in eps])
    return out


def evaluate_expert(expert: Any, room: str = "room_a", episodes_per_goal: int = 30, **kwargs: Any) -> EvalResult:
    """``evaluate_policy`` with a ``FrozenExpert``'s deterministic ``act``."""
    return evaluate_policy(expert.act, room=room, episodes_per_goal=episodes_per_goal, **kwargs)


def main(argv: list[str] | None = None) -> None:
    import torch

    from .checkpoint import load_expert

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default=None, help="expert directory (default: the shipped Room A expert)")
    parser.add_argument("--room", default="room_a")
    parser.add_argument("--episodes-per-goal", type=int, default=30)
    parser.add_argument("--seed", type=int, default=10_000)
    parser.add_argument("--scripted", action="store_true", help="evaluate the scripted goal-seeking baseline")
    parser.add_argument("--output", type=Path, default=None, help="write the result as JSON here")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    policy = scripted_policy if args.scripted else load_expert(args.checkpoint).act
    result = evaluate_policy(policy, args.room, args.episodes_per_goal, args.seed, progress=True)
    print(result.table())
    if args.output:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(json.dumps(result.to_dict(), indent=2) + "\n")


if __name__ == "__main__":
    main()
