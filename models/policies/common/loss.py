"""The latent-alignment objective (paper Sec. "Training Objective" and App. "Training Objectives").

    L = lambda1 * L_contrast(z_hat, z) + (1 - lambda1) * ||z_hat - z||^2
        + lambda2 * ||pi_a(z_hat) - pi_a(z)||^2

``L_contrast`` is the symmetric InfoNCE with cosine similarity and a fixed temperature; ``pi_a`` is the
frozen expert head's output *before* its ``[-1, 1]`` clamp (the paper's "action logits"). Both squared
norms are means over elements (``F.mse_loss``) so the weights mean the same at every d_z.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
import torch.nn.functional as F

LAMBDA_CONTRAST = 0.8  # paper: "we have used both lambda1 = 0.8 and lambda2 = 1"
LAMBDA_ACTION = 1.0


def symmetric_info_nce(
    z_hat: torch.Tensor, z: torch.Tensor, temperature: float, sample_ids: torch.Tensor | None = None
) -> torch.Tensor:
    """Symmetric InfoNCE over a batch: row i's positive is column i, every other column a negative.

    ``sample_ids`` (B,) marks rows that share one target (augmented views of one frame folded into the
    batch): pairs with the same id but a different row are neither positive nor negative (masked out),
    so a frame's own latent is never pushed away from its other views.
    """
    logits = F.normalize(z_hat, dim=-1) @ F.normalize(z, dim=-1).T / temperature
    if sample_ids is not None:
        same = sample_ids[:, None] == sample_ids[None, :]
        same.fill_diagonal_(False)
        logits = logits.masked_fill(same, float("-inf"))
    labels = torch.arange(logits.shape[0], device=logits.device)
    return 0.5 * (F.cross_entropy(logits, labels) + F.cross_entropy(logits.T, labels))


def alignment_loss(
    z_hat: torch.Tensor,
    z: torch.Tensor,
    head_logits: Callable[[torch.Tensor], torch.Tensor],
    temperature: float,
    lambda_contrast: float = LAMBDA_CONTRAST,
    lambda_action: float = LAMBDA_ACTION,
    sample_ids: torch.Tensor | None = None,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The total loss and each term (unweighted) under its own name, for logging."""
    contrast = symmetric_info_nce(z_hat, z, temperature, sample_ids)
    latent_mse = F.mse_loss(z_hat, z)
    with torch.no_grad():
        target_logits = head_logits(z)
    action_consistency = F.mse_loss(head_logits(z_hat), target_logits)
    total = lambda_contrast * contrast + (1.0 - lambda_contrast) * latent_mse + lambda_action * action_consistency
    return total, {"contrastive": contrast, "latent_mse": latent_mse, "action_consistency": action_consistency}
