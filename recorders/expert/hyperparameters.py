"""The expert trainer's nested hyperparameters (``TrainConfig.warm_start``, ``.dagger``, ``.ppo``), and the reader
of the flat form that checkpoints written before the nesting store. No MuJoCo, no torch: the expert's card reads
a checkpoint's training config through ``nested_training_config`` without importing the sim.

Flags are ``--warm_start.<field>``, ``--dagger.<field>``, ``--ppo.<field>``, as lerobot nests its configs. The
shipped experts (v1-v5) store ``training.config`` flat: ``warm_start`` (the method), ``warm_start_<field>``,
``dagger_<field>`` and the PPO fields at the top level; ``flat_field_names`` maps each to its new place.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, fields
from typing import Any, Literal, get_args

WarmStart = Literal["bc", "dagger"]


@dataclass
class WarmStartConfig:
    """Behaviour cloning of a geodesic planner (privileged: world pose + occupancy map) before PPO, and with
    ``method = "dagger"`` the DAgger rounds of ``TrainConfig.dagger`` after it. Most likely to change:
    ``episodes_per_goal`` (0 trains PPO from scratch), ``method``. docs/expert.md, "Warm start from a planner"."""

    method: WarmStart = "bc"  # bc: one-shot cloning of the planner demos; dagger: then DAgger rounds
    episodes_per_goal: int = 16  # planner episodes per goal in env.room (0: PPO from scratch)
    episodes_per_goal_procedural: int = 2  # planner episodes per goal in each procedural room
    noise: float = 0.3  # std of the Gaussian noise on executed planner actions (labels are clean)
    epochs: int = 15  # BC epochs (actor: MSE to planner actions; critic: MSE to returns)
    clearance: float = 0.17  # m the planner keeps from obstacles beyond the robot radius
    label_clip: float = 1.0  # planner labels clipped to +- this (0.5 = the 20 rad/s wheel limit; 1: the box)


@dataclass
class DaggerConfig:
    """DAgger on the planner (used when ``warm_start.method = "dagger"``; docs/expert.md "Expert v3"): after the BC
    round, roll out the student, label every visited state with the planner's action there, aggregate, refit;
    repeat. Most likely to change: ``iterations``, ``max_minutes``."""

    iterations: int = 6  # DAgger rounds after the BC round
    episodes_per_goal: int = 4  # student episodes per goal in env.room per round
    episodes_procedural: int = 600  # student episodes per round in the procedural rooms (random room, goal)
    beta: float = 0.5  # round 1's probability that a step executes the planner's action (else the student's)
    beta_decay: float = 0.5  # round i's beta = beta * beta_decay ** (i - 1)
    epochs: int = 4  # epochs over the aggregated data per round, continuing from the current weights
    max_minutes: float = 0.0  # > 0: start no new round after this many minutes of warm start
    select: bool = True  # keep the round with the best eval_rooms mean SR (then SPL), else the last


@dataclass
class PPOConfig:
    """PPO after the warm start, with stable-baselines3's names (``PPO(...)``'s arguments and ``policy_kwargs``).
    Fine-tuning a cloned actor, so gentle: docs/expert.md says why each value. Most likely to change:
    ``learning_rate``, ``gamma``."""

    learning_rate: float = 5e-5  # Adam step size, linearly decayed to lr_final_fraction of it (small: fine-tuning)
    lr_final_fraction: float = 0.1  # the learning rate at the end, as a fraction of learning_rate
    n_steps: int = 256  # rollout length per env; batch = n_steps * num_envs (4096)
    batch_size: int = 1024  # minibatch size
    n_epochs: int = 5  # passes over each rollout
    gamma: float = 0.99  # discount (horizon ~100 steps, enough to value a detour around furniture)
    gae_lambda: float = 0.95  # GAE lambda
    clip_range: float = 0.1  # PPO ratio clip
    ent_coef: float = 0.0  # entropy bonus
    vf_coef: float = 0.5  # value-loss weight
    max_grad_norm: float = 1.0  # gradient clipping
    target_kl: float | None = 0.02  # early-stop an update when KL exceeds this (None: off)
    log_std_init: float = -2.0  # initial log std (std 0.14: explore near the cloned actor; |a| > 0.5 saturates)
    ortho_init: bool = True  # SB3's orthogonal init
    critic_dims: tuple[int, ...] = (256, 256)  # value MLP (not shipped with the expert)


# The flat names of the form before the nesting (experts v1-v5 store it): prefix + nested field.
_FLAT_PREFIXES = {"warm_start": "warm_start_", "dagger": "dagger_", "ppo": ""}
_NESTED = {"warm_start": WarmStartConfig, "dagger": DaggerConfig, "ppo": PPOConfig}


def flat_field_names() -> dict[str, tuple[str, str]]:
    """Each flat field name of the form before the nesting -> (sub-config, field): ``warm_start`` ->
    (warm_start, method), ``warm_start_epochs`` -> (warm_start, epochs), ``dagger_beta`` -> (dagger, beta),
    ``gamma`` -> (ppo, gamma). The renamed flags are these names as ``--<flat>`` -> ``--<sub-config>.<field>``."""
    names = {"warm_start": ("warm_start", "method")}
    for group, config_class in _NESTED.items():
        for f in fields(config_class):
            if f.name != "method":
                names[_FLAT_PREFIXES[group] + f.name] = (group, f.name)
    return names


def nested_training_config(stored: dict[str, Any]) -> dict[str, Any]:
    """A stored ``training.config`` (``config_dict``) in the nested form: one written before the nesting (flat
    ``warm_start_*``, ``dagger_*`` and PPO fields, ``warm_start`` the method) is regrouped, a nested one returned
    as it is (a copy). Fields neither form knows (v1's ``room``, ``env_overrides``) stay at the top level."""
    if any(isinstance(stored.get(group), dict) for group in _NESTED):
        return json.loads(json.dumps(stored))
    flat = flat_field_names()
    out: dict[str, Any] = {}
    for key, value in stored.items():
        if key in flat:
            group, name = flat[key]
            out.setdefault(group, {})[name] = value
        else:
            out[key] = value
    return out


def renamed_flags(args: list[str]) -> str | None:
    """A one-line message naming each flag of ``args`` in the form before the nesting with its new name
    (``--warm_start_epochs`` is now ``--warm_start.epochs``, ``--gamma`` ``--ppo.gamma``, ``--warm_start dagger``
    ``--warm_start.method dagger``), or None when there is none."""
    flat = flat_field_names()
    found = []
    for i, arg in enumerate(args):
        if not arg.startswith("--"):
            continue
        name, _, value = arg[2:].partition("=")
        if name == "warm_start":  # still a flag: draccus's config file for the warm_start group
            value = value or (args[i + 1] if i + 1 < len(args) else "")
            if value in get_args(WarmStart):
                found.append(f"--warm_start {value} is now --warm_start.method {value}")
        elif name in flat:
            group, field_name = flat[name]
            found.append(f"--{name} is now --{group}.{field_name}")
    if not found:
        return None
    return ", ".join(found) + " (the warm start, DAgger and PPO settings are nested configs; docs/expert.md)"
