"""The one interface every frozen vision-language backbone offers (paper: "Visual-Linguistic Adapter").

``encode_images(images) -> (patches (B, N, D_img), pooled (B, D))``: ``patches`` is the vision tower's
last hidden state (the paper's V_t, "we just take the output of the last hidden state"), ``pooled`` the
projected image embedding (PELA's input).

``encode_text(texts) -> (T (B, D_txt), pooled (B, D))``: ``T`` is the global text embedding LCLAA and
LCBC read, ``pooled`` the projected text embedding PELA reads. Which tensor is ``T`` for each family is
stated by that family's class docstring.

Images arrive as LeRobot gives them (float CHW in [0, 1], shape (B, 3, H, W)) or as the env renders them
(uint8 HWC, shape (B, H, W, 3) or (H, W, 3)); preprocessing is the model's own image processor.

A backbone is frozen: eval mode, ``requires_grad=False`` on every parameter, and ``encode_*`` run under
``torch.no_grad``. It is never saved inside a policy checkpoint: a checkpoint records ``name_or_path``
and ``weights_hash`` and refuses a different backbone on load. The families keep their ``transformers``
model outside the module tree (``backbone.model``), so a policy that holds a backbone as an attribute
gets none of its weights in ``state_dict()`` or ``parameters()``, while ``policy.to(device)`` still
moves it.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


class BackboneError(ValueError):
    """A backbone cannot be loaded or used; the message names the id, path or field and what was expected."""


@dataclass(frozen=True)
class BackboneDims:
    """Widths a policy needs to build its layers before seeing any data."""

    image_dim: int  # D_img: width of one patch token
    num_patches: int  # N: patch tokens per image
    text_dim: int  # D_txt: width of T
    embed_dim: int  # D: width of the pooled (projected) image and text embeddings


class Backbone(torch.nn.Module):
    """Abstract frozen backbone; families subclass it (``models/backbones/families.py``).

    ``load_backbone`` (``models/backbones/loading.py``) is the one way to get one."""

    family: str = "abstract"  # the loading code path (the snapshot's model_type): siglip, siglip2, clip
    identity: str = ""  # the published model it is (siglip2 for SigLIP2's model_type-siglip checkpoints too)
    name_or_path: str = ""
    dims: BackboneDims

    def encode_images(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        raise NotImplementedError

    def encode_text(self, texts: list[str]) -> tuple[torch.Tensor, torch.Tensor]:
        raise NotImplementedError

    def encode_tokens(
        self, input_ids: torch.Tensor, attention_mask: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``encode_text`` on text already tokenized by this backbone's tokenizer (lerobot's
        ``TokenizerProcessorStep`` set up by ``loading.tokenizer_step_settings``): the same ``(T, pooled)``."""
        raise NotImplementedError

    def weights_hash(self) -> str:
        """A stable hex digest of the weights (policy checkpoints record it and refuse a mismatch)."""
        raise NotImplementedError

    def fingerprint(self) -> str:
        """A hex digest of everything that decides the features: weights, model and preprocessing configs
        (the embedding cache is keyed by it)."""
        raise NotImplementedError

    @property
    def device(self) -> torch.device:
        """Where ``encode_*`` run and return their tensors."""
        raise NotImplementedError

    @property
    def dtype(self) -> torch.dtype:
        """The dtype of the weights and of the returned features."""
        raise NotImplementedError
