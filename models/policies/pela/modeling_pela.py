"""PELAPolicy: frozen VLM pooled embeddings [image ; text] -> MLP -> z_hat -> frozen expert head."""

from __future__ import annotations

import torch

from ..common.loss import alignment_loss
from ..common.modeling_common import LCLACommonPolicy, mlp
from .configuration_pela import PELAConfig


class PELAPolicy(LCLACommonPolicy):
    config_class = PELAConfig
    name = "pela"

    def build_adapter(self, dims) -> None:  # noqa: ANN001
        self.adapter = mlp([2 * dims.embed_dim, *self.config.hidden_dims, self.config.latent_dim], self.config.dropout)

    def target_keys(self) -> list[str]:
        return [self.config.latent_key]

    def predict(self, features: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return {"z_hat": self.adapter(torch.cat([features["image_pooled"], features["text_pooled"]], dim=-1))}

    def compute_loss(self, outputs, targets, sample_ids):  # noqa: ANN001
        c = self.config
        return alignment_loss(
            outputs["z_hat"],
            targets[c.latent_key],
            self.expert.logits,
            c.contrastive_temperature,
            c.lambda_contrast,
            c.lambda_action,
            sample_ids,
        )
