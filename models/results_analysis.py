"""Where the policies' gap to the expert comes from (``make results``, part 2 of the results issue): measured on
held-out seeds and on the recorded states, each a resumable stage of ``models.results`` whose result the report
(``models.results_report``) turns into tables.

- ``hint``: how much expert v5's latent and action lean on the pursuit-hint slot (the last obstacle slot, the
  geodesic planner's pursuit point, computed from the whole map: nothing a camera sees directly): relative
  latent change and action change over the recorded states with that slot zeroed, and the expert's SR driving
  with it zeroed.
- ``latent_noise``: the expert with isotropic Gaussian noise on its own latent at each policy's validation latent
  RMSE: the SR that latent error alone would cost if it were unstructured.
- ``oracle``: the same alignment recipe (loss, optimiser, epochs, frames) on an oracle input, the privileged
  state instead of images (an MLP state -> z): can the recipe reach the expert at all?
- ``scale``: LCLAA trained on 1/4 and 1/2 of the training episodes beside the full run: is data the lever?
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

logger = logging.getLogger(__name__)

HINT_SLOT = slice(156, 159)  # the last of the 50 obstacle triples (9 base features first): the pursuit hint
ORACLE_HIDDEN = (512, 512)  # the oracle MLP's hidden widths (state 159 -> 512 -> 512 -> z)


def _states(dataset: str) -> np.ndarray:
    from lcla_data import schema
    from lcla_data.dataset import read_frames

    return np.asarray(read_frames(Path(dataset), [schema.STATE])[schema.STATE], np.float32)


def _eval_state_agent(fn: Any, name: str, out: Path, episodes_per_goal: int, protocols: list[str], seed: int,
                      progress: bool) -> dict[str, Any]:
    """``fn`` ((N, 159) -> (N, 2)) driven in both rooms under ``protocols``: {protocol: {room: summary}}."""
    from models.eval.evaluate import evaluate_agent, protocol_env
    from recorders.episodes import StateAgent
    from recorders.sim.config import EnvConfig

    agent = StateAgent(fn, name)
    results: dict[str, dict[str, Any]] = {}
    for protocol in protocols:
        for room in ("room_a", "room_b"):
            env = protocol_env(EnvConfig(domain_randomization=False), room, protocol)
            results.setdefault(protocol, {})[room] = evaluate_agent(agent, env, episodes_per_goal, seed, num_envs=8,
                                                                    progress=progress)["summary"]
    return results


def hint_sensitivity(dataset: str, out: Path, episodes_per_goal: int, protocols: list[str], seed: int,
                     progress: bool = False) -> dict[str, Any]:
    import torch

    from lcla_data import schema
    from recorders.expert import load_expert

    torch.set_num_threads(1)
    expert = load_expert(None)
    tap = schema.DEFAULT_LATENT_DIM
    states = _states(dataset)
    zeroed = states.copy()
    zeroed[:, HINT_SLOT] = 0.0
    z, z0 = expert.encode(states, tap), expert.encode(zeroed, tap)
    a, a0 = expert.act(states), expert.act(zeroed)
    rel = np.linalg.norm(z - z0, axis=1) / np.maximum(np.linalg.norm(z, axis=1), 1e-9)

    def without_hint(obs: np.ndarray) -> np.ndarray:
        obs = np.array(obs, np.float32)
        obs[:, HINT_SLOT] = 0.0
        return expert.act(obs)

    return {"frames": int(len(states)), "latent_relative_change_mean": float(rel.mean()),
            "latent_relative_change_median": float(np.median(rel)),
            "action_mse": float(np.mean((a - a0) ** 2)), "action_mse_scale": float(np.mean(a ** 2)),
            "sr_without_hint": _eval_state_agent(without_hint, "expert_no_hint", out, episodes_per_goal, protocols,
                                                 seed, progress)}


def latent_noise(validation: dict[str, dict[str, float]], out: Path, episodes_per_goal: int, protocols: list[str],
                 seed: int, progress: bool = False) -> dict[str, Any]:
    from lcla_data import schema
    from recorders.expert import load_expert
    from recorders.expert.analysis import noisy_latent_policy

    expert = load_expert(None)
    results = {}
    for name, metrics in validation.items():
        if "latent_mse" not in metrics:
            continue
        sigma = float(np.sqrt(metrics["latent_mse"]))
        rng = np.random.default_rng([seed, 1])
        results[name] = {"sigma": sigma, "sr": _eval_state_agent(
            noisy_latent_policy(expert, schema.DEFAULT_LATENT_DIM, sigma, rng), f"expert_noise_{name}", out,
            episodes_per_goal, protocols, seed, progress)}
    return results


def oracle(dataset: str, out: Path, epochs: int, batch_size: int, episodes_per_goal: int, protocols: list[str],
           seed: int, progress: bool = False) -> dict[str, Any]:
    """The alignment loss (``models.policies.common.loss.alignment_loss``, the paper's weights) and the policies'
    optimiser (AdamW 3e-4, weight decay 1e-4, clip 1) on an MLP from the privileged state to the expert's z."""
    import torch
    from torch import nn

    from lcla_data import schema
    from models.policies.common.loss import LAMBDA_ACTION, LAMBDA_CONTRAST, alignment_loss
    from recorders.expert import load_expert

    torch.manual_seed(seed)
    expert = load_expert(None)
    tap, actor = schema.DEFAULT_LATENT_DIM, expert.actor
    states = torch.from_numpy(_states(dataset))
    with torch.no_grad():
        targets = actor.encode(states, tap)
    widths = [states.shape[1], *ORACLE_HIDDEN, tap]
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(widths[:-1], widths[1:], strict=True)):
        layers += [nn.Linear(a, b)] + ([nn.GELU()] if i < len(widths) - 2 else [])
    mlp = nn.Sequential(*layers)
    optimizer = torch.optim.AdamW(mlp.parameters(), lr=3e-4, weight_decay=1e-4)
    scale = actor.obs_scale
    generator = torch.Generator().manual_seed(seed)
    losses = []
    for _ in range(epochs):
        for idx in torch.randperm(len(states), generator=generator).split(batch_size):
            z_hat = mlp(states[idx] / scale)
            loss, _ = alignment_loss(z_hat, targets[idx], lambda z: actor.head_logits(z, tap), 0.1, LAMBDA_CONTRAST,
                                     LAMBDA_ACTION, idx)
            optimizer.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(mlp.parameters(), 1.0)
            optimizer.step()
        losses.append(float(loss))
    mlp.eval()
    with torch.no_grad():
        z_hat = mlp(states / scale)
        cosine = float(nn.functional.cosine_similarity(z_hat, targets, dim=-1).mean())

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return actor.act_from_latent(mlp(torch.as_tensor(obs, dtype=torch.float32) / scale), tap).numpy()

    return {"parameters": sum(p.numel() for p in mlp.parameters()), "epochs": epochs, "last_loss": losses[-1],
            "train_latent_cosine": cosine,
            "sr": _eval_state_agent(act, "oracle_state_mlp", out, episodes_per_goal, protocols, seed, progress)}
