"""LCBCPolicy: frozen VLM -> LCLAA encoder -> trainable action MLP -> action (no expert)."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from lcla_data import schema

from ..common.modeling_common import LCLACommonPolicy, mlp
from ..lclaa.adapter import LCLAAAdapter
from .configuration_lcbc import LCBCConfig


class LCBCPolicy(LCLACommonPolicy):
    config_class = LCBCConfig
    name = "lcbc"
    uses_expert = False
    reads_pooled_image = False  # patches and text only

    def build_adapter(self, dims) -> None:  # noqa: ANN001
        c = self.config
        self.encoder = LCLAAAdapter.from_config(c, dims.image_dim, dims.text_dim, c.encoder_dim)
        self.action_head = mlp([c.encoder_dim, c.head_hidden_dim, schema.ACTION_DIM])

    def target_keys(self) -> list[str]:
        return [schema.ACTION]

    def predict(self, features: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        embedding, alpha = self.encoder(features["patches"], features["text"])
        return {"action_logits": self.action_head(embedding), "alpha": alpha}

    def action_from_outputs(self, outputs: dict[str, torch.Tensor]) -> torch.Tensor:
        return outputs["action_logits"].clamp(-1.0, 1.0)

    def compute_loss(self, outputs, targets, sample_ids):  # noqa: ANN001
        action_mse = F.mse_loss(outputs["action_logits"], targets[schema.ACTION])
        return action_mse, {"action_mse": action_mse}
