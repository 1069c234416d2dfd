"""LCLAAConfig: the Language-Conditioned Latent Alignment Adapter (paper Sec. "LCLAA", App. A)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from lerobot.configs import PreTrainedConfig

from ..common.configuration_common import LCLACommonConfig


@PreTrainedConfig.register_subclass("lclaa")
@dataclass
class LCLAAConfig(LCLACommonConfig):
    """LCLAA maps patch tokens V (N x D_img) and the text embedding T (D_txt) of a frozen VLM to the
    expert latent z_hat (d_z); the frozen expert head acts on it.

    The fields a user most likely changes: ``backbone``, ``latent_dim``; for ablations ``attend`` and
    ``gumbel_noise``. The defaults give about 13 M adapter parameters at SigLIP2-base dims (paper
    Table 1: 13.0 M).

    Args:
        hidden_dim: H, the shared hidden width of every stage.
        num_heads: Heads of the patch self-attention and of each cross-attention block.
        num_queries: M, learnable query tokens beside the text query.
        num_blocks: B, stacked cross-attention blocks (cross-attention + FFN, residuals).
        ffn_multiplier: FFN width of a block as a multiple of H.
        score_hidden_dim: Hidden width of the scoring MLP g.
        score_temperature: tau of the patch softmax alpha = softmax(s / tau).
        gumbel_noise: Add Gumbel(0, 1) noise to the scores in training (paper: "optionally").
        attend: "bottleneck" (the paper: keys and values from x_bar only) or "patches" (all
            contextualised patches: an ablation that bypasses the bottleneck).
        dropout: Dropout in attention and FFN layers.
    """

    hidden_dim: int = 512
    num_heads: int = 8
    num_queries: int = 8
    num_blocks: int = 2
    ffn_multiplier: int = 4
    score_hidden_dim: int = 512
    score_temperature: float = 1.0
    gumbel_noise: bool = False
    attend: Literal["bottleneck", "patches"] = "bottleneck"
    dropout: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.hidden_dim % self.num_heads:
            raise ValueError(
                f"policy.hidden_dim: {self.hidden_dim} is not divisible by policy.num_heads={self.num_heads}"
            )
        if self.score_temperature <= 0:
            raise ValueError(f"policy.score_temperature: expected > 0, found {self.score_temperature}")
