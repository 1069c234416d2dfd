"""A geodesic planner on the room's occupancy grid, used only to warm-start PPO (behaviour cloning).

The planner is privileged beyond the expert's observation (it reads the robot's world pose and the
occupancy map); PPO then fine-tunes the cloned actor on the 159-d state alone. ``warm_start`` fills
an SB3 PPO policy's actor (MSE to the planner's actions) and critic (regression on the discounted
training-objective returns of the same episodes).
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
import torch
from scipy.sparse.csgraph import dijkstra
from tqdm import tqdm

from recorders.sim.config import EnvConfig
from recorders.sim.controllers import steer, wrap_angle
from recorders.sim.occupancy import grid_graph, inflate

logger = logging.getLogger(__name__)


class GeodesicPlanner:
    """Steers toward the lowest-geodesic-distance free cell ``lookahead`` metres around the robot, on the
    static map's grid graph (``recorders.sim.occupancy``) inflated by the robot radius plus ``clearance``."""

    def __init__(self, env: Any, clearance: float = 0.22, lookahead: float = 0.45):
        env = env.unwrapped
        self.env, self.map = env, env.map
        cell = self.map.cell
        self.free = ~inflate(self.map.occupied, env.config.robot_radius + clearance, cell)
        self.graph = grid_graph(self.free, cell)
        self.xs, self.ys = self.map.cell_centers()
        ring = int(round(lookahead / cell))
        ry, rx = np.mgrid[-ring:ring + 1, -ring:ring + 1]
        keep = (rx**2 + ry**2 <= ring**2) & (rx**2 + ry**2 >= (ring // 2) ** 2)
        self.offsets = np.stack([ry[keep], rx[keep]], axis=1)
        self._fields: dict[tuple[float, float], np.ndarray] = {}

    def field(self, goal: np.ndarray) -> np.ndarray:
        key = (round(float(goal[0]), 3), round(float(goal[1]), 3))
        if key not in self._fields:
            inside = ((self.xs[None, :] - goal[0]) ** 2 + (self.ys[:, None] - goal[1]) ** 2
                      < (self.env.config.success_distance - 0.35) ** 2) & self.free
            sources = np.flatnonzero(inside)
            dist = dijkstra(self.graph, directed=False, indices=sources, min_only=True)
            self._fields[key] = dist.reshape(self.free.shape)
        return self._fields[key]

    def action(self) -> np.ndarray:
        env = self.env
        x, y, yaw = env.robot_pose()
        goal = env.goal_position
        field = self.field(goal)
        r = int(round((y - self.map.origin[1]) / self.map.cell))
        c = int(round((x - self.map.origin[0]) / self.map.cell))
        target = goal
        if np.hypot(goal[0] - x, goal[1] - y) > env.config.success_distance - 0.3:
            cand = self.offsets + (r, c)
            h, w = field.shape
            ok = (cand[:, 0] >= 0) & (cand[:, 0] < h) & (cand[:, 1] >= 0) & (cand[:, 1] < w)
            cand = cand[ok]
            values = field[cand[:, 0], cand[:, 1]]
            if np.isfinite(values).any():
                best = cand[int(np.argmin(values))]
                target = np.array([self.xs[best[1]], self.ys[best[0]]])
        return steer(wrap_angle(math.atan2(target[1] - y, target[0] - x) - yaw), slow_turns=2.0)


def collect_demonstrations(env_config: EnvConfig | str, episodes_per_goal: int, action_noise: float, seed: int,
                           reward_fn: Any, gamma: float, clearance: float = 0.22) -> dict[str, np.ndarray]:
    """Planner episodes for every goal; the executed action gets N(0, action_noise) (DART-style), the
    recorded label is the clean planner action. Also returns the discounted returns of ``reward_fn``'s
    reward (truncated episodes are not bootstrapped; the planner times out rarely)."""
    from recorders.sim import make_env

    env = reward_fn(make_env(env_config))
    planner = GeodesicPlanner(env, clearance=clearance)
    rng = np.random.default_rng(seed)
    obs_list, act_list, ret_list = [], [], []
    successes, episodes = 0, 0
    jobs = [(g, i) for g in env.unwrapped.spec_room.goal_names for i in range(episodes_per_goal)]
    for goal, i in tqdm(jobs, desc="planner demos", unit="ep", mininterval=10.0):
        obs, _ = env.reset(seed=seed + i, options={"goal": goal})
        rewards = []
        noise = action_noise if i % 4 else 0.0  # every fourth episode clean
        while True:
            label = planner.action()
            obs_list.append(obs)
            act_list.append(label)
            obs, reward, term, trunc, info = env.step(np.clip(label + rng.normal(0, noise, 2), -1, 1))
            rewards.append(reward)
            if term or trunc:
                break
        episodes += 1
        successes += int(info["is_success"])
        ret, returns = 0.0, []
        for rwd in reversed(rewards):
            ret = rwd + gamma * ret
            returns.append(ret)
        ret_list.extend(reversed(returns))
    logger.info("planner: %d episodes, success %.3f, %d samples", episodes, successes / episodes, len(obs_list))
    return {"obs": np.asarray(obs_list, np.float32), "actions": np.asarray(act_list, np.float32),
            "returns": np.asarray(ret_list, np.float32), "success_rate": np.float32(successes / episodes)}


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
            idx = perm[k:k + batch]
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
