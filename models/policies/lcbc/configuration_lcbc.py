"""LCBCConfig: Language-Conditioned Behaviour Cloning (paper Sec. "Baselines": the latent-alignment ablation)."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.configs import PreTrainedConfig

from ..lclaa.configuration_lclaa import LCLAAConfig


@PreTrainedConfig.register_subclass("lcbc")
@dataclass
class LCBCConfig(LCLAAConfig):
    """LCBC uses the same backbone and LCLAA encoder, producing an ``encoder_dim`` vector, then a trainable
    MLP ``encoder_dim -> head_hidden_dim -> action`` (paper: 256 -> 128 -> action, the expert head's shape)
    trained on the expert's recorded actions with MSE. No expert at deployment: ``expert_path``,
    ``latent_dim`` and the alignment weights are unused.

    Args:
        encoder_dim: Width of the encoder output (paper: 256).
        head_hidden_dim: Hidden width of the action MLP (paper: 128).
    """

    encoder_dim: int = 256
    head_hidden_dim: int = 128
