"""The privileged expert's actor, ``obs(159) -> 512 -> 256 -> 128 -> action(2)``, and its frozen form.

Paper: "PPO policy ... MLP of the form obs -> 512 -> 256 -> 128 -> action". Hidden activation: ELU
(Isaac Lab / rsl_rl's default for this actor). The input passes a fixed, non-trainable affine
normalisation (``obs_scale``: per-index divisors chosen from the observation's units, see
``default_obs_scale``); it has no parameters to learn and is stored with the weights.

A latent tap d_z in ``LATENT_TAPS`` names the hidden layer of that width; ``z = encode(s, d_z)`` is the
activation *after* its ELU, and ``act_from_latent(z, d_z)`` runs the rest of the network (the frozen
action head). ``act(s)`` is the deterministic (mean) action clipped to the env's ``[-1, 1]`` box, as
Stable-Baselines3's ``predict(deterministic=True)`` and the env's own clip apply it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from .spec import ACTION_DIM, ACTIVATION, HIDDEN_DIMS, LATENT_TAPS, OBS_DIM, OBS_LAYOUT, default_obs_scale

__all__ = ["ACTION_DIM", "LATENT_TAPS", "OBS_DIM", "OBS_LAYOUT", "ExpertActor", "FrozenExpert", "default_obs_scale"]


def _activation(name: str) -> nn.Module:
    table = {"elu": nn.ELU, "relu": nn.ReLU, "tanh": nn.Tanh}
    if name not in table:
        raise ValueError(f"activation: expected one of {sorted(table)}, found {name!r}")
    return table[name]()


class ExpertActor(nn.Module):
    """The actor MLP. Layer i (``hidden[i]``) is ``Linear`` + activation; ``head`` maps 128 -> 2."""

    def __init__(
        self,
        obs_dim: int = OBS_DIM,
        action_dim: int = ACTION_DIM,
        hidden_dims: Sequence[int] = HIDDEN_DIMS,
        activation: str = ACTIVATION,
        obs_scale: np.ndarray | None = None,
    ):
        super().__init__()
        self.obs_dim, self.action_dim = int(obs_dim), int(action_dim)
        self.hidden_dims = tuple(int(h) for h in hidden_dims)
        self.activation_name = activation
        scale = default_obs_scale(obs_dim) if obs_scale is None else np.asarray(obs_scale, np.float32)
        if scale.shape != (obs_dim,):
            raise ValueError(f"obs_scale: expected shape ({obs_dim},), found {scale.shape}")
        self.register_buffer("obs_scale", torch.as_tensor(scale, dtype=torch.float32).clone())
        dims = (self.obs_dim, *self.hidden_dims)
        self.hidden = nn.ModuleList(
            nn.Sequential(nn.Linear(dims[i], dims[i + 1]), _activation(activation)) for i in range(len(dims) - 1)
        )
        self.head = nn.Linear(dims[-1], self.action_dim)

    def tap_index(self, latent_dim: int) -> int:
        if latent_dim not in self.hidden_dims:
            raise ValueError(f"latent_dim: expected one of {self.hidden_dims}, found {latent_dim!r}")
        return self.hidden_dims.index(latent_dim)

    def encode_all(self, obs: torch.Tensor) -> dict[int, torch.Tensor]:
        h = obs / self.obs_scale
        out: dict[int, torch.Tensor] = {}
        for width, layer in zip(self.hidden_dims, self.hidden, strict=True):
            h = layer(h)
            out[width] = h
        return out

    def encode(self, obs: torch.Tensor, latent_dim: int) -> torch.Tensor:
        stop = self.tap_index(latent_dim)
        h = obs / self.obs_scale
        for layer in self.hidden[: stop + 1]:
            h = layer(h)
        return h

    def head_logits(self, z: torch.Tensor, latent_dim: int) -> torch.Tensor:
        """The action head's output before the ``[-1, 1]`` clamp (the paper's "action logits").

        Differentiable in ``z`` (no clamp, so no gradient dies where the clamp would saturate); the
        adapters' action-consistency loss compares these."""
        h = z
        for layer in self.hidden[self.tap_index(latent_dim) + 1 :]:
            h = layer(h)
        return self.head(h)

    def act_from_latent(self, z: torch.Tensor, latent_dim: int) -> torch.Tensor:
        return self.head_logits(z, latent_dim).clamp(-1.0, 1.0)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.act_from_latent(self.encode(obs, self.hidden_dims[-1]), self.hidden_dims[-1])

    def architecture(self) -> dict[str, Any]:
        return {
            "obs_dim": self.obs_dim,
            "action_dim": self.action_dim,
            "hidden_dims": list(self.hidden_dims),
            "activation": self.activation_name,
        }


ArrayLike = np.ndarray | torch.Tensor


def tensors_hash(module: nn.Module) -> str:
    """sha256 over a module's state_dict (names, dtypes, shapes, bytes), in name order: the identity of
    an expert that datasets, policy checkpoints and cards record."""
    import hashlib

    digest = hashlib.sha256()
    for name, tensor in sorted(module.state_dict().items()):
        t = tensor.detach().cpu().contiguous()
        digest.update(f"{name}:{t.dtype}:{tuple(t.shape)}".encode())
        digest.update(t.view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return digest.hexdigest()


class FrozenExpert:
    """A trained actor with no trainable parameters, in eval mode, taking numpy or torch input.

    Every method accepts a state of shape ``(obs_dim,)`` or ``(N, obs_dim)`` (numpy or torch) and returns
    the same type and leading shape. Computation is float32 on CPU unless ``to(device)`` is called.
    """

    def __init__(self, actor: ExpertActor, config: dict[str, Any] | None = None):
        actor.eval()
        for p in actor.parameters():
            p.requires_grad_(False)
        self.actor = actor
        self.config: dict[str, Any] = dict(config or {})
        self.config.setdefault("architecture", actor.architecture())
        self.config.setdefault("latent_taps", list(actor.hidden_dims))

    # ---------------------------------------------------------------- construction
    @classmethod
    def random(cls, seed: int = 0, **arch: Any) -> FrozenExpert:
        """A randomly initialised frozen expert (tests and demos that must not depend on training)."""
        gen_state = torch.random.get_rng_state()
        torch.manual_seed(seed)
        try:
            actor = ExpertActor(**arch)
        finally:
            torch.random.set_rng_state(gen_state)
        return cls(actor, {"source": f"random(seed={seed})"})

    def to(self, device: str | torch.device) -> FrozenExpert:
        self.actor.to(device)
        return self

    # ---------------------------------------------------------------- properties
    @property
    def obs_dim(self) -> int:
        return self.actor.obs_dim

    @property
    def action_dim(self) -> int:
        return self.actor.action_dim

    @property
    def latent_taps(self) -> tuple[int, ...]:
        return self.actor.hidden_dims

    @property
    def device(self) -> torch.device:
        return self.actor.obs_scale.device

    def weights_hash(self) -> str:
        """``tensors_hash`` of the actor (what a policy checkpoint's ``expert_hash`` holds)."""
        return tensors_hash(self.actor)

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.actor.parameters())

    # ---------------------------------------------------------------- the interface
    def _in(self, x: ArrayLike, width: int, what: str) -> tuple[torch.Tensor, bool, bool]:
        is_numpy = not isinstance(x, torch.Tensor)
        t = torch.as_tensor(np.asarray(x, np.float32)) if is_numpy else x
        if t.ndim not in (1, 2) or t.shape[-1] != width:
            raise ValueError(f"{what}: expected shape ({width},) or (N, {width}), found {tuple(t.shape)}")
        squeeze = t.ndim == 1
        t = t.to(device=self.device, dtype=torch.float32)
        return (t.unsqueeze(0) if squeeze else t), is_numpy, squeeze

    @staticmethod
    def _out(t: torch.Tensor, is_numpy: bool, squeeze: bool) -> ArrayLike:
        t = t.squeeze(0) if squeeze else t
        return t.cpu().numpy() if is_numpy else t

    @torch.no_grad()
    def act(self, state: ArrayLike) -> ArrayLike:
        t, is_numpy, squeeze = self._in(state, self.obs_dim, "state")
        return self._out(self.actor(t), is_numpy, squeeze)

    @torch.no_grad()
    def encode(self, state: ArrayLike, latent_dim: int) -> ArrayLike:
        t, is_numpy, squeeze = self._in(state, self.obs_dim, "state")
        return self._out(self.actor.encode(t, latent_dim), is_numpy, squeeze)

    @torch.no_grad()
    def act_from_latent(self, z: ArrayLike, latent_dim: int) -> ArrayLike:
        self.actor.tap_index(latent_dim)
        t, is_numpy, squeeze = self._in(z, latent_dim, f"latent (d_z={latent_dim})")
        return self._out(self.actor.act_from_latent(t, latent_dim), is_numpy, squeeze)

    @torch.no_grad()
    def encode_all(self, state: ArrayLike) -> dict[int, ArrayLike]:
        """All taps from one forward pass: ``{512: z512, 256: z256, 128: z128}``."""
        t, is_numpy, squeeze = self._in(state, self.obs_dim, "state")
        return {k: self._out(v, is_numpy, squeeze) for k, v in self.actor.encode_all(t).items()}

    def __repr__(self) -> str:
        arch = self.actor.architecture()
        return (
            f"FrozenExpert({arch['obs_dim']} -> {' -> '.join(map(str, arch['hidden_dims']))} -> "
            f"{arch['action_dim']}, {arch['activation']}, source={self.config.get('source', '?')!r})"
        )
