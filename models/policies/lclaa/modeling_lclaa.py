"""LCLAAPolicy: frozen VLM -> LCLAA adapter -> z_hat -> frozen expert head -> action."""

from __future__ import annotations

import torch

from ..common.loss import alignment_loss
from ..common.modeling_common import LCLACommonPolicy
from .adapter import LCLAAAdapter
from .configuration_lclaa import LCLAAConfig


class LCLAAPolicy(LCLACommonPolicy):
    """Trained by latent alignment on ``expert.latent_{d_z}``; deploys ``expert.act_from_latent(z_hat)``.

    ``last_alpha`` holds the patch weights alpha (B, N) of the latest ``select_action``.
    """

    config_class = LCLAAConfig
    name = "lclaa"
    reads_pooled_image = False  # patches and text only

    def build_adapter(self, dims) -> None:  # noqa: ANN001
        self.adapter = LCLAAAdapter.from_config(self.config, dims.image_dim, dims.text_dim, self.config.latent_dim)

    def target_keys(self) -> list[str]:
        return [self.config.latent_key]

    def predict(self, features: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        z_hat, alpha = self.adapter(features["patches"], features["text"])
        return {"z_hat": z_hat, "alpha": alpha}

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
