"""A geodesic planner on the room's exact shortest paths, used only to warm-start PPO (behaviour cloning).

The planner is privileged beyond the expert's observation (it reads the robot's world pose and the
room's obstacle geometry); PPO then fine-tunes the cloned actor on the 159-d state alone. ``warm_start`` fills
an SB3 PPO policy's actor (MSE to the planner's actions) and critic (regression on the discounted
training-objective returns of the same episodes).
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from recorders.episodes import EpisodeRun, outcome_name
from recorders.sim.config import EnvConfig
from recorders.sim.controllers import steer, wrap_angle

logger = logging.getLogger(__name__)


class GeodesicPlanner:
    """Pure pursuit on the exact shortest path (``recorders.sim.pursuit.PathGuide``: the geodesic of SPL's L)
    over the obstacles inflated by the robot radius plus ``clearance`` (then smaller fallback clearances where a
    gap closes that free space): steers toward the point ``lookahead`` metres along the path to a disc 0.35 m
    inside the success radius. An env whose ``path_hint`` is ``"pursuit"`` with the same clearance and
    lookahead shares its guide, so the label steers at exactly the hinted point."""

    def __init__(self, env: Any, clearance: float = 0.22, lookahead: float = 0.45):
        from recorders.sim.pursuit import PathGuide

        env = env.unwrapped
        self.env = env
        guide = env.path_guide
        if guide is None or not guide.matches(clearance, lookahead):
            guide = PathGuide(env.spec_room, env.model, env.config, clearance, lookahead, env.geodesic)
        self.guide = guide

    def target(self) -> np.ndarray:
        """The pursuit point: ``lookahead`` metres along the shortest path (the goal once close to it)."""
        x, y, _ = self.env.robot_pose()
        return self.guide.target(np.array([x, y]), self.env.goal_position)[0]

    def action(self) -> np.ndarray:
        x, y, yaw = self.env.robot_pose()
        target = self.target()
        return steer(wrap_angle(math.atan2(target[1] - y, target[0] - x) - yaw), slow_turns=2.0)


def collect_demonstrations(
    env_config: EnvConfig | str,
    episodes_per_goal: int,
    action_noise: float,
    seed: int,
    reward_fn: Any,
    gamma: float,
    clearance: float = 0.22,
    label_clip: float = 1.0,
    built: tuple[Any, GeodesicPlanner] | None = None,
) -> dict[str, np.ndarray]:
    """Planner episodes for every goal; the executed action gets N(0, action_noise) (DART-style), the
    recorded label is the clean planner action. Also returns the discounted returns of ``reward_fn``'s
    reward (truncated episodes are not bootstrapped; the planner times out rarely). ``built``: an already
    wrapped env and its planner for ``env_config`` (then neither is built again)."""
    if built is None:
        from recorders.sim import make_env

        env = reward_fn(make_env(env_config))
        planner = GeodesicPlanner(env, clearance=clearance)
    else:
        env, planner = built
    jobs = [
        (g, seed + i, action_noise if i % 4 else 0.0)  # every fourth episode clean
        for g in env.unwrapped.spec_room.goal_names
        for i in range(episodes_per_goal)
    ]
    demos = labelled_episodes(env, planner, jobs, np.random.default_rng(seed), gamma, label_clip=label_clip)
    logger.info(
        "planner: %d episodes, success %.3f, %d samples", demos["episodes"], demos["success_rate"], len(demos["obs"])
    )
    return demos


def labelled_episodes(
    env: Any,
    planner: GeodesicPlanner,
    jobs: list[tuple[str, int, float]],
    rng: np.random.Generator,
    gamma: float,
    student: Any = None,
    beta: float = 1.0,
    label_clip: float = 1.0,
) -> dict[str, np.ndarray]:
    """Run ``jobs`` (goal, reset seed, action noise) in ``env`` and label every visited state with the planner's
    action from that state, clipped to +-``label_clip`` (0.5: the wheel-speed limit, 20 rad/s; 1: the action box).

    Each step executes, with probability ``beta``, the planner's action + N(0, noise), else ``student(obs)``
    (DAgger's mixture; ``student=None`` is ``beta = 1``). The planner is stateless: it replans the exact
    geodesic from the current pose every call, so its label depends only on pose, goal and map. Each episode is a
    ``recorders.episodes.EpisodeRun`` (the one episode loop), its success its ``outcome_name``. Returns
    obs, actions (labels), discounted ``gamma`` returns of the env's reward, success rate, episodes and the
    fraction of steps the student drove."""
    obs_list, act_list, ret_list = [], [], []
    successes = student_steps = 0
    for goal, seed, noise in tqdm(jobs, desc="labelled episodes", unit="ep", mininterval=10.0):
        run = EpisodeRun(env, seed, goal)
        rewards = []
        while True:
            label = planner.action()
            obs_list.append(run.state)
            act_list.append(np.clip(label, -label_clip, label_clip))
            if student is not None and rng.random() >= beta:
                action = np.asarray(student(run.state), np.float32)
                student_steps += 1
            else:
                action = np.clip(label + rng.normal(0, noise, 2), -1, 1)
            ended = run.step(action)
            rewards.append(run.reward)
            if ended:
                break
        successes += int(outcome_name(run.info) == "success")
        ret, returns = 0.0, []
        for rwd in reversed(rewards):
            ret = rwd + gamma * ret
            returns.append(ret)
        ret_list.extend(reversed(returns))
    episodes = max(len(jobs), 1)
    return {
        "obs": np.asarray(obs_list, np.float32).reshape(-1, env.observation_space.shape[0]),
        "actions": np.asarray(act_list, np.float32).reshape(-1, 2),
        "returns": np.asarray(ret_list, np.float32),
        "success_rate": np.float32(successes / episodes),
        "episodes": len(jobs),
        "student_fraction": np.float32(student_steps / max(len(obs_list), 1)),
    }


def warm_start(policy: Any, demos: dict[str, np.ndarray], epochs: int, seed: int, lr: float = 1e-3) -> dict:
    """Fit the SB3 policy's mean action to the planner (MSE) and its value to the returns (MSE)."""
    gen = torch.Generator().manual_seed(seed)
    obs = torch.as_tensor(demos["obs"])
    actions = torch.as_tensor(demos["actions"])
    returns = torch.as_tensor(demos["returns"]).unsqueeze(1)
    params = [p for n, p in policy.named_parameters() if n != "log_std"]
    opt = torch.optim.Adam(params, lr=lr)
    n, batch = len(obs), 512
    logs = {}
    for epoch in tqdm(range(epochs), desc="warm start", mininterval=10.0):
        perm = torch.randperm(n, generator=gen)
        tot_a = tot_v = 0.0
        for k in range(0, n, batch):
            idx = perm[k : k + batch]
            features = policy.extract_features(obs[idx], policy.features_extractor)
            latent_pi, latent_vf = policy.mlp_extractor(features)
            mean = policy.action_net(latent_pi)
            value = policy.value_net(latent_vf)
            loss_a = torch.nn.functional.mse_loss(mean, actions[idx])
            loss_v = torch.nn.functional.mse_loss(value, returns[idx])
            opt.zero_grad()
            (loss_a + 0.1 * loss_v).backward()
            opt.step()
            tot_a += loss_a.item() * len(idx)
            tot_v += loss_v.item() * len(idx)
        logs = {"epoch": epoch, "action_mse": tot_a / n, "value_mse": tot_v / n}
    logger.info("warm start: %s", logs)
    return logs
