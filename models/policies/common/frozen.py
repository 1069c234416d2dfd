"""The frozen parts a policy runs on but never trains or saves: the VLM backbone and the expert head.

A policy checkpoint stores only adapter weights. Its config records what it was trained against (the
backbone's ``name_or_path`` and ``weights_hash``, the expert checkpoint's weights hash and d_z); on load
``check_identity`` compares them with what was actually loaded and refuses a mismatch in one line.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import torch
from torch import nn

from models.backbones import load_backbone
from recorders.expert import load_expert
from recorders.expert.network import tensors_hash  # one implementation (modeling_common imports it from here)

if TYPE_CHECKING:
    from models.backbones.base import Backbone
    from recorders.expert.network import FrozenExpert


class PolicyCheckpointError(ValueError):
    """A policy config or checkpoint does not match the backbone, expert or data it is used with."""


def freeze(module: nn.Module) -> nn.Module:
    module.eval()
    for p in module.parameters():
        p.requires_grad_(False)
    return module


class ExpertHead(nn.Module):
    """The frozen expert's action head from tap ``latent_dim``: ``z -> logits`` and ``z -> action``.

    ``encode`` is the expert's own latent for a privileged state (the target when a batch carries the
    state but not the recorded latent: lerobot's processor pipeline keeps only ``observation.*``,
    ``action`` and a few metadata keys, so ``expert.latent_*`` does not reach ``forward`` under
    ``lerobot-train``; the recorded latents equal ``encode(state)``, see DESIGN.md). ``logits`` is
    the head before the ``[-1, 1]`` clamp (differentiable in z: the action-consistency
    loss); ``act`` is the deployed action, clamped as the env applies it.
    """

    def __init__(self, expert: FrozenExpert, latent_dim: int):
        super().__init__()
        if latent_dim not in expert.latent_taps:
            raise PolicyCheckpointError(
                f"policy.latent_dim: {latent_dim} is not a latent tap of the expert {expert.config.get('source')!r} "
                f"(taps {list(expert.latent_taps)})"
            )
        self.actor = freeze(expert.actor)
        self.latent_dim = latent_dim
        self.source = str(expert.config.get("source", "?"))

    @torch.no_grad()
    def encode(self, state: torch.Tensor) -> torch.Tensor:
        """z = the expert's latent at this tap for privileged state ``state`` (the alignment target)."""
        return self.actor.encode(state, self.latent_dim)

    def logits(self, z: torch.Tensor) -> torch.Tensor:
        return self.actor.head_logits(z, self.latent_dim)

    def act(self, z: torch.Tensor) -> torch.Tensor:
        return self.actor.act_from_latent(z, self.latent_dim)

    def weights_hash(self) -> str:
        return tensors_hash(self.actor)


def load_frozen_expert(path: str | Path | None, latent_dim: int) -> ExpertHead:
    """The expert checkpoint at ``path`` (``None``: the shipped default expert; a shipped name such as ``room_a``) as a
    frozen head."""

    return ExpertHead(load_expert(path), latent_dim)


def load_frozen_backbone(name_or_path: str) -> Backbone:
    return freeze(load_backbone(name_or_path))


def check_identity(field: str, recorded: str, found: str, what: str) -> None:
    """Refuse a checkpoint whose recorded ``field`` differs from what was loaded ("" = not yet recorded)."""
    if recorded and recorded != found:
        raise PolicyCheckpointError(
            f"policy.{field}: the checkpoint was trained against {what} {recorded[:16]}..., "
            f"but the one loaded has {found[:16]}...; load the matching {what.split()[0]} or retrain"
        )
