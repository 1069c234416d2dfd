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
- ``oracle_online``: ``lcla-align-online``'s rounds on that oracle (its own mixed rollouts labelled by the frozen
  expert, aggregated, retrained): where perception is perfect, does on-policy alignment close the gap?
- ``scale``: LCLAA trained on 1/4 and 1/2 of the training episodes beside the full run: is data the lever?
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from lcla_data import schema
from lcla_data.dataset import read_frames
from models.eval.evaluate import evaluate_agent, protocol_env
from recorders.agents import StateAgent
from recorders.episodes import EpisodeRun, outcome_name
from recorders.expert.analysis import noisy_latent_policy
from recorders.sim.config import EnvConfig
from recorders.sim.env import ObjectNavEnv

logger = logging.getLogger(__name__)

HINT_SLOT = slice(156, 159)  # the last of the 50 obstacle triples (9 base features first): the pursuit hint
ORACLE_HIDDEN = (512, 512)  # the oracle MLP's hidden widths (state 159 -> 512 -> 512 -> z)


def _states(dataset: str) -> np.ndarray:
    return np.asarray(read_frames(Path(dataset), [schema.STATE])[schema.STATE], np.float32)


def _eval_state_agent(
    fn: Any,
    name: str,
    out: Path,
    episodes_per_goal: int,
    protocols: list[str],
    seed: int,
    progress: bool,
    env: Any = None,
    max_goals: int | None = None,
) -> dict[str, Any]:
    """``fn`` ((N, 159) -> (N, 2)) driven in both rooms under ``protocols``: {protocol: {room: summary}}.
    ``env``: the evaluation's ``EnvConfig`` (default: the main evaluation's, no domain randomisation)."""

    agent = StateAgent(fn, name)
    results: dict[str, dict[str, Any]] = {}
    for protocol in protocols:
        for room in ("room_a", "room_b"):
            config = protocol_env(env or EnvConfig(domain_randomization=False), room, protocol)
            results.setdefault(protocol, {})[room] = evaluate_agent(
                agent, config, episodes_per_goal, seed, num_envs=8, progress=progress, max_goals=max_goals
            )["summary"]
    return results


def hint_sensitivity(
    dataset: str, out: Path, episodes_per_goal: int, protocols: list[str], seed: int, progress: bool = False
) -> dict[str, Any]:
    import torch

    from recorders.expert import load_expert  # lazy: torch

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

    return {
        "frames": int(len(states)),
        "latent_relative_change_mean": float(rel.mean()),
        "latent_relative_change_median": float(np.median(rel)),
        "action_mse": float(np.mean((a - a0) ** 2)),
        "action_mse_scale": float(np.mean(a**2)),
        "sr_without_hint": _eval_state_agent(
            without_hint, "expert_no_hint", out, episodes_per_goal, protocols, seed, progress
        ),
    }


def latent_noise(
    validation: dict[str, dict[str, float]],
    out: Path,
    episodes_per_goal: int,
    protocols: list[str],
    seed: int,
    progress: bool = False,
) -> dict[str, Any]:
    from recorders.expert import load_expert  # lazy: torch

    expert = load_expert(None)
    results = {}
    for name, metrics in validation.items():
        if "latent_mse" not in metrics:
            continue
        sigma = float(np.sqrt(metrics["latent_mse"]))
        rng = np.random.default_rng([seed, 1])
        results[name] = {
            "sigma": sigma,
            "sr": _eval_state_agent(
                noisy_latent_policy(expert, schema.DEFAULT_LATENT_DIM, sigma, rng),
                f"expert_noise_{name}",
                out,
                episodes_per_goal,
                protocols,
                seed,
                progress,
            ),
        }
    return results


def _oracle_mlp(state_dim: int, latent_dim: int) -> Any:
    from torch import nn

    widths = [state_dim, *ORACLE_HIDDEN, latent_dim]
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(widths[:-1], widths[1:], strict=True)):
        layers += [nn.Linear(a, b)] + ([nn.GELU()] if i < len(widths) - 2 else [])
    return nn.Sequential(*layers)


def _fit_oracle(mlp: Any, states: Any, actor: Any, epochs: int, batch_size: int, seed: int) -> dict[str, float]:
    """The alignment loss and the policies' optimiser on ``mlp`` (state -> z) over ``states``, ``epochs`` passes."""
    import torch
    from torch import nn

    from models.policies.common.loss import LAMBDA_ACTION, LAMBDA_CONTRAST, alignment_loss  # lazy: lerobot

    tap, scale = schema.DEFAULT_LATENT_DIM, actor.obs_scale
    with torch.no_grad():
        targets = actor.encode(states, tap)
    optimizer = torch.optim.AdamW(mlp.parameters(), lr=3e-4, weight_decay=1e-4)
    generator = torch.Generator().manual_seed(seed)
    mlp.train()
    loss = torch.zeros(())
    for _ in range(epochs):
        for idx in torch.randperm(len(states), generator=generator).split(batch_size):
            z_hat = mlp(states[idx] / scale)
            loss, _ = alignment_loss(
                z_hat, targets[idx], lambda z: actor.head_logits(z, tap), 0.1, LAMBDA_CONTRAST, LAMBDA_ACTION, idx
            )
            optimizer.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(mlp.parameters(), 1.0)
            optimizer.step()
    mlp.eval()
    with torch.no_grad():
        cosine = float(nn.functional.cosine_similarity(mlp(states / scale), targets, dim=-1).mean())
    return {"last_loss": float(loss.detach()), "train_latent_cosine": cosine}


def _oracle_act(mlp: Any, actor: Any) -> Any:
    import torch

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            z = mlp(torch.as_tensor(np.asarray(obs), dtype=torch.float32) / actor.obs_scale)
            return actor.act_from_latent(z, schema.DEFAULT_LATENT_DIM).numpy()

    return act


def oracle(
    dataset: str,
    out: Path,
    epochs: int,
    batch_size: int,
    episodes_per_goal: int,
    protocols: list[str],
    seed: int,
    progress: bool = False,
) -> dict[str, Any]:
    """The alignment loss (``models.policies.common.loss.alignment_loss``, the paper's weights) and the policies'
    optimiser (AdamW 3e-4, weight decay 1e-4, clip 1) on an MLP from the privileged state to the expert's z."""
    import torch

    from recorders.expert import load_expert  # lazy: torch

    torch.manual_seed(seed)
    actor = load_expert(None).actor
    states = torch.from_numpy(_states(dataset))
    mlp = _oracle_mlp(states.shape[1], schema.DEFAULT_LATENT_DIM)
    fit = _fit_oracle(mlp, states, actor, epochs, batch_size, seed)
    return {
        "parameters": sum(p.numel() for p in mlp.parameters()),
        "epochs": epochs,
        **fit,
        "sr": _eval_state_agent(
            _oracle_act(mlp, actor), "oracle_state_mlp", out, episodes_per_goal, protocols, seed, progress
        ),
    }


def drive_mixed(
    act: Any, expert: Any, beta: float, frames: int, seed: int, room: str = "room_a", env: Any = None
) -> dict[str, Any]:
    """DAgger's data collection on the privileged state: episodes of ``room`` (random starts and goals, env seeds
    ``seed + i``) where each step executes the expert's action with probability ``beta``, else ``act``'s, until
    ``frames`` states are visited (``env``: the ``EnvConfig`` besides room and start, default the evaluation's).
    Returns the visited states and the rollouts' success rate."""
    from dataclasses import replace

    env = ObjectNavEnv(config=replace(env or EnvConfig(domain_randomization=False), room=room, start="random"))
    rng = np.random.default_rng([seed, 2])
    states: list[np.ndarray] = []
    outcomes = []
    try:
        while len(states) < frames:
            run = EpisodeRun(env, seed + len(outcomes), None)  # the env draws the goal
            while not run.done:
                obs = run.state
                states.append(np.asarray(obs, np.float32))
                run.step((expert.act(obs[None]) if rng.random() < beta else act(obs[None]))[0])
            outcomes.append(outcome_name(run.info) == "success")
    finally:
        env.close()
    return {"states": np.stack(states), "episodes": len(outcomes), "success_rate": float(np.mean(outcomes))}


def oracle_online(
    dataset: str,
    out: Path,
    epochs: int,
    batch_size: int,
    episodes_per_goal: int,
    protocols: list[str],
    seed: int,
    rounds: int = 4,
    frames_per_round: int = 4000,
    beta0: float = 0.5,
    beta_decay: float = 0.5,
    epochs_per_round: int = 1,
    progress: bool = False,
    env: Any = None,
    max_goals: int | None = None,
) -> dict[str, Any]:
    """``lcla-align-online``'s rounds on the oracle input (the privileged state, no images): round 0 is ``oracle``'s
    offline MLP; round k drives it beta_k-mixed with the expert in Room A (random starts, seeds never the
    evaluation's), labels the visited states with the frozen expert's latents, aggregates and retrains from
    round k - 1's weights. Where perception is perfect, does on-policy alignment close the covariate shift?"""
    import torch

    from recorders.expert import load_expert  # lazy: torch

    torch.manual_seed(seed)
    expert = load_expert(None)
    actor = expert.actor
    states = torch.from_numpy(_states(dataset))
    mlp = _oracle_mlp(states.shape[1], schema.DEFAULT_LATENT_DIM)
    fit = _fit_oracle(mlp, states, actor, epochs, batch_size, seed)
    table = [
        {
            "round": 0,
            "beta": None,
            "frames_added": 0,
            "aggregate_frames": len(states),
            **fit,
            "sr": _eval_state_agent(
                _oracle_act(mlp, actor),
                "oracle_round0",
                out,
                episodes_per_goal,
                protocols,
                seed,
                progress,
                env,
                max_goals,
            ),
        }
    ]
    for k in range(1, rounds + 1):
        beta = beta0 * beta_decay ** (k - 1)
        visited = drive_mixed(_oracle_act(mlp, actor), expert, beta, frames_per_round, 2_000_000 + 100_000 * k, env=env)
        states = torch.cat([states, torch.from_numpy(visited["states"])])
        fit = _fit_oracle(mlp, states, actor, epochs_per_round, batch_size, seed + k)
        table.append(
            {
                "round": k,
                "beta": beta,
                "frames_added": len(visited["states"]),
                "aggregate_frames": len(states),
                "rollout_success_rate": visited["success_rate"],
                **fit,
                "sr": _eval_state_agent(
                    _oracle_act(mlp, actor),
                    f"oracle_round{k}",
                    out,
                    episodes_per_goal,
                    protocols,
                    seed,
                    progress,
                    env,
                    max_goals,
                ),
            }
        )
        logger.info("oracle round %d: %s", k, table[-1])
    return {"parameters": sum(p.numel() for p in mlp.parameters()), "rounds": table}
