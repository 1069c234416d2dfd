"""DAgger on the geodesic planner (``TrainConfig.warm_start.method = "dagger"``): the warm start after one-shot cloning.

Round 0 is the BC warm start (planner demonstrations, ``collect_warm_start``). Each round i >= 1 rolls out the
current student (the SB3 actor's mean action, clipped, as the frozen expert acts), each step replaced with
probability beta_i by the planner's noisy action, in Room A (``dagger.episodes_per_goal`` per goal) and in random
(room, goal) pairs of the procedural training rooms (``dagger.episodes_procedural``); every visited state is
labelled with the planner's action from that state (``labelled_episodes``: the planner replans from the pose, it
keeps no path state); the labels are aggregated with all earlier rounds' and the actor refit by MSE
(``warm_start``, ``dagger.epochs`` epochs, from the current weights). Each round is evaluated on ``eval_rooms``
and saved as ``output_dir/expert_dagger_<i>``; ``dagger.json`` logs every round.
"""

from __future__ import annotations

import copy
import json
import logging
import time
from dataclasses import replace
from typing import Any

import numpy as np

from recorders.sim import make_env

from .evaluate import evaluate_policy
from .objective import wrap_training_reward
from .room_pool import training_rooms
from .train_config import TrainConfig, expert_config

logger = logging.getLogger(__name__)

# planner, checkpoint and network import torch: they load inside the functions that need them.


def validate_dagger(cfg: TrainConfig) -> None:
    """Raise a ``ValueError`` naming the ``TrainConfig`` field whose warm-start / DAgger value is out of range."""
    warm, dagger = cfg.warm_start, cfg.dagger
    checks = [
        ("warm_start.label_clip", warm.label_clip, warm.label_clip > 0, "a positive bound"),
        ("dagger.iterations", dagger.iterations, dagger.iterations >= 0, "an integer >= 0"),
        ("dagger.episodes_per_goal", dagger.episodes_per_goal, dagger.episodes_per_goal >= 0, "an integer >= 0"),
        ("dagger.episodes_procedural", dagger.episodes_procedural, dagger.episodes_procedural >= 0, "an integer >= 0"),
        ("dagger.beta", dagger.beta, 0.0 <= dagger.beta <= 1.0, "a probability in [0, 1]"),
        ("dagger.beta_decay", dagger.beta_decay, 0.0 <= dagger.beta_decay <= 1.0, "a factor in [0, 1]"),
        ("dagger.epochs", dagger.epochs, dagger.epochs >= 1, "an integer >= 1"),
        ("dagger.max_minutes", dagger.max_minutes, dagger.max_minutes >= 0, "minutes >= 0 (0: no limit)"),
    ]
    for name, value, ok, expected in checks:
        if not ok:
            raise ValueError(f"TrainConfig.{name}: expected {expected}, found {value!r}")
    if warm.method == "dagger" and warm.episodes_per_goal <= 0:
        raise ValueError(
            "TrainConfig.warm_start.episodes_per_goal: warm_start.method 'dagger' needs the BC round's "
            f"planner episodes (> 0), found {warm.episodes_per_goal}"
        )
    if warm.method == "dagger" and dagger.episodes_per_goal == 0 and dagger.episodes_procedural == 0:
        raise ValueError(
            "TrainConfig.dagger.episodes_per_goal: both it and dagger.episodes_procedural are 0; "
            "expected student episodes in at least one"
        )


def build_labelling_envs(cfg: TrainConfig) -> list[tuple[str, Any, Any]]:
    """(room, env wrapped in the training reward, planner) for every training room, built once."""
    from .planner import GeodesicPlanner  # lazy: torch

    built = []
    for room in training_rooms(cfg.env.room, cfg.procedural_rooms, cfg.procedural_seed):
        env = wrap_training_reward(cfg, make_env(cfg.env.with_overrides(room=room)))
        built.append((room, env, GeodesicPlanner(env, clearance=cfg.warm_start.clearance)))
    return built


def round_beta(cfg: TrainConfig, round_index: int) -> float:
    """beta of DAgger round ``round_index`` >= 1: ``dagger.beta * dagger.beta_decay ** (round_index - 1)``."""
    return float(cfg.dagger.beta * cfg.dagger.beta_decay ** (round_index - 1))


def dagger_round(cfg: TrainConfig, built: list[tuple[str, Any, Any]], student: Any, round_index: int) -> dict:
    """One round's student rollouts and planner labels (``labelled_episodes``) over ``built``'s rooms."""
    from .planner import labelled_episodes  # lazy: torch

    beta = round_beta(cfg, round_index)
    seed = cfg.seed + 200_000 + 10_000 * round_index  # apart from the BC round's 50_000 + 1000 k + i
    rng = np.random.default_rng(seed)
    base_room, base_env, base_planner = built[0]
    parts = []
    warm, dagger, gamma = cfg.warm_start, cfg.dagger, cfg.ppo.gamma
    if dagger.episodes_per_goal > 0:
        goals = base_env.unwrapped.spec_room.goal_names
        jobs = [(g, seed + i, warm.noise) for g in goals for i in range(dagger.episodes_per_goal)]
        parts.append(labelled_episodes(base_env, base_planner, jobs, rng, gamma, student, beta, warm.label_clip))
    procedural = built[1:]
    if procedural and dagger.episodes_procedural > 0:
        picks = rng.integers(len(procedural), size=dagger.episodes_procedural)
        for k in np.unique(picks):
            _, env, planner = procedural[k]
            goals = env.unwrapped.spec_room.goal_names
            n = int((picks == k).sum())
            jobs = [
                (goals[int(rng.integers(len(goals)))], seed + 1000 * (int(k) + 1) + i, warm.noise) for i in range(n)
            ]
            parts.append(labelled_episodes(env, planner, jobs, rng, gamma, student, beta, warm.label_clip))
    out = {key: np.concatenate([p[key] for p in parts]) for key in ("obs", "actions", "returns")}
    episodes = [p["episodes"] for p in parts]
    out["success_rate"] = float(np.average([p["success_rate"] for p in parts], weights=episodes))
    out["student_fraction"] = float(
        np.average([p["student_fraction"] for p in parts], weights=[len(p["obs"]) for p in parts])
    )
    out["episodes"], out["beta"] = int(sum(episodes)), beta
    return out


def evaluate_student(cfg: TrainConfig, act: Any) -> dict[str, dict[str, float]]:
    """SR, SPL, collisions of ``act`` in each of ``eval_rooms`` (``eval_episodes_per_goal``, seeds 12345 + i)."""
    keys = ("success_rate", "spl", "collision_rate", "timeout_rate")
    per_room = {}
    for room in cfg.eval_rooms or (cfg.env.room,):
        result = evaluate_policy(
            act, replace(cfg.env, room=room, domain_randomization=False), cfg.eval_episodes_per_goal, seed=12_345
        )
        per_room[room] = {k: float(result.overall[k]) for k in keys}
    per_room["mean"] = {k: float(np.mean([m[k] for m in per_room.values()])) for k in keys}
    return per_room


def run_dagger(
    cfg: TrainConfig, policy: Any, demos: dict[str, np.ndarray], built: list[tuple[str, Any, Any]], started: float
) -> dict[str, Any]:
    """DAgger rounds 1..``dagger.iterations`` on ``policy`` (already fit to ``demos``, round 0). Leaves the
    selected round's weights in ``policy``; returns the log (also ``output_dir/dagger.json``)."""
    from .checkpoint import actor_from_sb3_policy, save_expert  # lazy: torch
    from .network import FrozenExpert  # lazy: torch
    from .planner import warm_start  # lazy: torch

    def snapshot(round_index: int, extra: dict) -> dict:
        expert = FrozenExpert(actor_from_sb3_policy(policy))
        evaluation = evaluate_student(cfg, expert.act)
        entry = {
            "round": round_index,
            "samples": int(len(demos["obs"])),
            **extra,
            "eval": evaluation,
            "minutes": round((time.time() - started) / 60, 2),
        }
        save_expert(
            expert,
            cfg.output_dir / f"expert_dagger_{round_index}",
            expert_config(cfg, 0, time.time() - started, evaluation["mean"]),
        )
        logger.info("dagger round %d: %s", round_index, json.dumps(entry))
        return entry

    history = [snapshot(0, {"planner_success": float(demos["success_rate"])})]
    states = [copy.deepcopy(policy.state_dict())]
    for i in range(1, cfg.dagger.iterations + 1):
        if cfg.dagger.max_minutes and (time.time() - started) / 60 >= cfg.dagger.max_minutes:
            logger.info("dagger: %.1f min >= dagger.max_minutes; stopping before round %d", cfg.dagger.max_minutes, i)
            break
        student = FrozenExpert(actor_from_sb3_policy(policy)).act
        new = dagger_round(cfg, built, student, i)
        demos = {key: np.concatenate([demos[key], new[key]]) for key in ("obs", "actions", "returns")}
        fit = warm_start(policy, demos, cfg.dagger.epochs, cfg.seed + i)
        history.append(
            snapshot(
                i,
                {
                    "beta": new["beta"],
                    "episodes": new["episodes"],
                    "new_samples": len(new["obs"]),
                    "rollout_success": new["success_rate"],
                    "student_fraction": new["student_fraction"],
                    "fit": fit,
                },
            )
        )
        states.append(copy.deepcopy(policy.state_dict()))
    keys = [(h["eval"]["mean"]["success_rate"], h["eval"]["mean"]["spl"]) for h in history]
    chosen = max(range(len(keys)), key=lambda k: (keys[k], k)) if cfg.dagger.select else len(history) - 1
    policy.load_state_dict(states[chosen])
    log = {"rounds": history, "chosen_round": chosen}
    (cfg.output_dir / "dagger.json").write_text(json.dumps(log, indent=2) + "\n")
    logger.info("dagger: kept round %d of %d (eval_rooms mean SR %.3f)", chosen, len(history) - 1, keys[chosen][0])
    return log
