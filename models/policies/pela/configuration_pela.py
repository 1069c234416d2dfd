"""PELAConfig: Pooled-Embedding Latent Alignment (paper Sec. "Baselines": the language-conditioning ablation)."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import PreTrainedConfig

from ..common.configuration_common import LCLACommonConfig


@PreTrainedConfig.register_subclass("pela")
@dataclass
class PELAConfig(LCLACommonConfig):
    """PELA concatenates the VLM's pooled (projected) image and text embeddings and maps them through an
    MLP ``embeddings -> 512 -> 512 -> z_hat`` (paper); same targets, loss and frozen head as LCLAA.
    About 1.2 M parameters at SigLIP2-base dims (paper Table 1: 1.2 M).

    Args:
        hidden_dims: Widths of the MLP's hidden layers (paper: 512, 512).
        dropout: Dropout after each hidden layer.
    """

    hidden_dims: list[int] = field(default_factory=lambda: [512, 512])
    dropout: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.hidden_dims or min(self.hidden_dims) <= 0:
            raise ValueError(f"policy.hidden_dims: expected positive widths, found {self.hidden_dims}")
