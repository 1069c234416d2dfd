"""Expert checkpoints: ``model.safetensors`` (actor weights + the fixed obs scale) and ``config.json``.

No pickles: the weights are safetensors, everything else is JSON. ``config.json`` records the
architecture, the observation layout, the action scale, the latent taps, the env config the expert was
trained on, and how it was made (command, git commit, time, evaluation).
"""

from __future__ import annotations

import json
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np
from safetensors.torch import load_file, save_file
from torch import nn

from lcla_data.files import read_json

from .checkpoint_config import (
    OBSERVATION_FIELDS,
    ExpertCheckpointError,
    check_observation_env,
    config_env_flags,
    git_commit,
    observation_env_flags,
)
from .network import ExpertActor, FrozenExpert
from .spec import (
    ACTION_DIM,
    CONFIG_NAME,
    DEFAULT_CHECKPOINT,
    LATENT_TAPS,
    OBS_DIM,
    OBS_LAYOUT,
    WEIGHTS_NAME,
    checkpoint_dir,
    shipped_names,
)

__all__ = [
    "CONFIG_NAME",
    "DEFAULT_CHECKPOINT",
    "OBSERVATION_FIELDS",
    "WEIGHTS_NAME",
    "ExpertCheckpointError",
    "actor_from_sb3_policy",
    "check_observation_env",
    "checkpoint_dir",
    "config_env_flags",
    "git_commit",
    "load_expert",
    "observation_env_flags",
    "save_expert",
]

FORMAT_VERSION = 1


def _jsonable(value: Any) -> Any:
    if is_dataclass(value) and not isinstance(value, type):
        return _jsonable(asdict(value))
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, np.generic):
        return value.item()
    return value


def save_expert(
    expert: FrozenExpert | ExpertActor, directory: str | Path, config: dict[str, Any] | None = None
) -> Path:
    """Write ``model.safetensors`` and ``config.json`` into ``directory`` (created); returns it.

    ``config`` is merged over the architecture fields derived from the network (those always win, so a
    config can never disagree with its weights). Typical keys: ``env_config``, ``training``, ``evaluation``.
    """
    actor = expert.actor if isinstance(expert, FrozenExpert) else expert
    if not isinstance(actor, ExpertActor):
        raise TypeError(f"save_expert: expected a FrozenExpert or ExpertActor, found {type(expert).__name__}")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    base = dict(expert.config) if isinstance(expert, FrozenExpert) else {}
    base.update(config or {})
    arch = actor.architecture()
    base.update(
        format_version=FORMAT_VERSION,
        architecture=arch,
        obs_dim=arch["obs_dim"],
        action_dim=arch["action_dim"],
        latent_taps=list(actor.hidden_dims),
        default_latent_tap=256 if 256 in actor.hidden_dims else actor.hidden_dims[-1],
        obs_layout=list(OBS_LAYOUT) if arch["obs_dim"] == len(OBS_LAYOUT) else base.get("obs_layout"),
        obs_normalization="obs / obs_scale (the 'obs_scale' tensor in model.safetensors), fixed, not learned",
        action="deterministic mean of the Gaussian policy, clipped to [-1, 1]",
        num_parameters=sum(p.numel() for p in actor.parameters()),
    )
    base.setdefault("action_scale", 40.0)  # rad/s per unit action, the env's EnvConfig.action_scale
    state = {k: v.detach().cpu().contiguous() for k, v in actor.state_dict().items()}
    save_file(state, str(directory / WEIGHTS_NAME), metadata={"format": "pt", "lcla": "expert"})
    (directory / CONFIG_NAME).write_text(json.dumps(_jsonable(base), indent=2, sort_keys=True) + "\n")
    return directory


def _require(config: dict[str, Any], field: str, path: Path) -> Any:
    if field not in config:
        raise ExpertCheckpointError(f"{path}: missing field {field!r}")
    return config[field]


def load_expert(
    directory: str | Path | None = None,
    tap: int | None = None,
    obs_dim: int | None = OBS_DIM,
    action_dim: int | None = ACTION_DIM,
) -> FrozenExpert:
    """Load a frozen expert from ``directory`` (default: ``DEFAULT_CHECKPOINT``, the newest shipped expert), a path or
    a shipped expert's name (``v5``, ``room_a`` or ``v1``: ``checkpoint_dir``).

    Validates the config against the weights and against what the caller expects: ``obs_dim`` and
    ``action_dim`` (pass ``None`` to skip) and, when given, that ``tap`` is one of the checkpoint's latent
    taps. Raises ``FileNotFoundError`` for a missing directory or file and ``ExpertCheckpointError``
    naming the file and field for any mismatch.
    """
    directory = checkpoint_dir(directory)
    weights_path, config_path = directory / WEIGHTS_NAME, directory / CONFIG_NAME
    for path in (weights_path, config_path):
        if not path.is_file():
            hint = (
                " (the shipped default expert; train it with `lcla-train-expert`)"
                if directory == DEFAULT_CHECKPOINT
                else f" (a directory, or a shipped expert's name: {', '.join(shipped_names())})"
            )
            raise FileNotFoundError(f"expert checkpoint file not found: {path}{hint}")
    config = read_json(config_path, "expert checkpoint config (lcla-train-expert writes it)", ExpertCheckpointError)
    version = _require(config, "format_version", config_path)
    if version != FORMAT_VERSION:
        raise ExpertCheckpointError(f"{config_path}: field 'format_version' is {version}, expected {FORMAT_VERSION}")
    arch = _require(config, "architecture", config_path)
    for field in ("obs_dim", "action_dim", "hidden_dims", "activation"):
        _require(arch, field, config_path)
    for field, expected in (("obs_dim", obs_dim), ("action_dim", action_dim)):
        if expected is not None and arch[field] != expected:
            raise ExpertCheckpointError(
                f"{config_path}: field 'architecture.{field}' is {arch[field]}, expected {expected}"
            )
    taps = list(_require(config, "latent_taps", config_path))
    if tap is not None and tap not in taps:
        raise ExpertCheckpointError(
            f"{config_path}: field 'latent_taps' is {taps}; requested tap {tap} is not one of them"
        )

    state = load_file(str(weights_path))
    actor = ExpertActor(arch["obs_dim"], arch["action_dim"], arch["hidden_dims"], arch["activation"])
    expected_shapes = {k: tuple(v.shape) for k, v in actor.state_dict().items()}
    found_shapes = {k: tuple(v.shape) for k, v in state.items()}
    if expected_shapes != found_shapes:
        diff = sorted(set(expected_shapes.items()) ^ set(found_shapes.items()))
        raise ExpertCheckpointError(
            f"{weights_path}: tensors do not match {config_path.name} 'architecture' {arch}; differing "
            f"(name, shape): {diff[:6]}"
        )
    actor.load_state_dict(state, strict=True)
    config["source"] = str(directory)
    return FrozenExpert(actor, config)


def actor_from_sb3_policy(policy: nn.Module, obs_scale: np.ndarray | None = None) -> ExpertActor:
    """Copy an SB3 ``ActorCriticPolicy`` built by ``train.py`` into an ``ExpertActor`` (no retraining).

    SB3 lays the actor out as ``mlp_extractor.policy_net = [Linear, act, Linear, act, Linear, act]`` and
    ``action_net = Linear``; our feature extractor holds the fixed ``obs_scale``.
    """
    linears = [m for m in policy.mlp_extractor.policy_net if isinstance(m, nn.Linear)]
    hidden = [m.out_features for m in linears]
    if tuple(hidden) != LATENT_TAPS:
        raise ExpertCheckpointError(f"SB3 policy: actor hidden widths {hidden}, expected {list(LATENT_TAPS)}")
    extractor = policy.features_extractor
    scale = getattr(extractor, "obs_scale", None)
    if obs_scale is None and scale is not None:
        obs_scale = scale.detach().cpu().numpy()
    actor = ExpertActor(linears[0].in_features, policy.action_net.out_features, hidden, "elu", obs_scale)
    for dst, src in zip(actor.hidden, linears, strict=True):
        dst[0].load_state_dict(src.state_dict())
    actor.head.load_state_dict(policy.action_net.state_dict())
    return actor
