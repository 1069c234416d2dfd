"""Stable-Baselines3 glue: the policy layout that exports to ``ExpertActor``, and pickle-free training
checkpoints (policy + Adam state as safetensors, counters as JSON) for resume."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from safetensors.torch import load_file, save_file
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from lcla_data.files import read_json

from .network import LATENT_TAPS, default_obs_scale

POLICY_NAME = "policy.safetensors"
OPTIMIZER_NAME = "optimizer.safetensors"
STATE_NAME = "trainer_state.json"


class ScaledObservation(BaseFeaturesExtractor):
    """``obs / obs_scale`` with a fixed (non-trainable) scale: the same first step as ``ExpertActor``."""

    def __init__(self, observation_space: gym.spaces.Box, obs_scale: list[float] | None = None):
        dim = int(observation_space.shape[0])
        super().__init__(observation_space, features_dim=dim)
        scale = default_obs_scale(dim) if obs_scale is None else np.asarray(obs_scale, np.float32)
        self.register_buffer("obs_scale", torch.as_tensor(scale, dtype=torch.float32).clone())

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return observations / self.obs_scale


def policy_kwargs(critic_dims: tuple[int, ...], log_std_init: float, ortho_init: bool) -> dict[str, Any]:
    """Actor ``[512, 256, 128]`` with ELU (exports to ``ExpertActor``); critic separate, ``critic_dims``."""
    return {
        "net_arch": {"pi": list(LATENT_TAPS), "vf": list(critic_dims)},
        "activation_fn": nn.ELU,
        "features_extractor_class": ScaledObservation,
        "log_std_init": log_std_init,
        "ortho_init": ortho_init,
    }


def save_training_state(model: Any, directory: Path, extra: dict[str, Any]) -> Path:
    """Policy (actor, critic, log_std) and Adam moments as safetensors; counters and config as JSON."""
    directory.mkdir(parents=True, exist_ok=True)
    policy_state = {k: v.detach().cpu().clone() for k, v in model.policy.state_dict().items()}  # clone: aliased buffers
    save_file(policy_state, str(directory / POLICY_NAME))
    opt = model.policy.optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    for index, slots in opt["state"].items():
        for name, value in slots.items():
            tensors[f"{index}.{name}"] = torch.as_tensor(value).detach().cpu().contiguous()
    save_file(tensors, str(directory / OPTIMIZER_NAME))
    groups = [{k: v for k, v in g.items()} for g in opt["param_groups"]]
    state = {"num_timesteps": int(model.num_timesteps), "optimizer_param_groups": groups, **extra}
    (directory / STATE_NAME).write_text(json.dumps(state, indent=2, default=str) + "\n")
    return directory


def load_training_state(model: Any, directory: Path) -> dict[str, Any]:
    """Restore what ``save_training_state`` wrote into an already-built PPO ``model``; returns the JSON."""
    for name in (POLICY_NAME, OPTIMIZER_NAME, STATE_NAME):
        if not (directory / name).is_file():
            raise FileNotFoundError(f"resume: {directory / name} not found (expected a training checkpoint)")
    model.policy.load_state_dict(load_file(str(directory / POLICY_NAME)), strict=True)
    state = read_json(directory / STATE_NAME, "training state of an lcla-train-expert checkpoint")
    flat = load_file(str(directory / OPTIMIZER_NAME))
    slots: dict[int, dict[str, torch.Tensor]] = {}
    for key, value in flat.items():
        index, name = key.split(".", 1)
        slots.setdefault(int(index), {})[name] = value
    opt_state = model.policy.optimizer.state_dict()
    opt_state["state"] = slots
    opt_state["param_groups"] = [
        {**saved, "params": current["params"]}
        for saved, current in zip(state["optimizer_param_groups"], opt_state["param_groups"], strict=True)
    ]
    model.policy.optimizer.load_state_dict(opt_state)
    model.num_timesteps = int(state["num_timesteps"])
    return state
