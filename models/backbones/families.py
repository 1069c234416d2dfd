"""The backbone families: SigLIP (and SigLIP2 fixed-resolution), SigLIP2 NaFlex and CLIP over ``transformers``.

Every family wraps one ``transformers`` dual encoder with its own image processor and tokenizer, frozen.
What each family returns from ``encode_images -> (patches, pooled)`` and ``encode_text -> (T, pooled)``:

* ``siglip`` (SigLIP, and SigLIP2 fixed resolution, which has a Gemma tokenizer)
    - patches: the vision tower's ``last_hidden_state`` (after its post-LayerNorm), all N = (H/p)^2
      tokens (SigLIP has no CLS token); pooled image: the attention-pooling (MAP) head's output.
    - T: the text tower's last-token hidden state after the final LayerNorm, before ``head``
      (D_txt = text hidden size); pooled text: ``head(T)``.
* ``siglip2`` (SigLIP2 NaFlex): as ``siglip``, with N = the image processor's fixed ``max_num_patches``;
  tokens past an image's own patch count are padding and set to 0.
* ``clip``
    - patches: the vision tower's ``last_hidden_state`` without its CLS token (index 0), so N = (H/p)^2
      spatial tokens as in SigLIP; pooled image: ``visual_projection(post_layernorm(CLS))``.
    - T: the EOS token's hidden state after the final LayerNorm (``text_model.pooler_output``);
      pooled text: ``text_projection(T)``.

So ``T`` is always the pooled text-tower state *before* the projection and the pooled pair are what the
family's contrastive loss compares (``get_image_features`` / ``get_text_features``), not L2-normalised.
CLIP's CLS token is left out of ``patches`` so that N is the same spatial grid for every family (an
adapter reads patch tokens as places in the image); the CLS summary is still in CLIP's pooled embedding.

Text is tokenised the way each checkpoint was trained (``TextPreprocessing``, as transformers' ``SiglipProcessor``,
``Siglip2Processor`` and ``CLIPProcessor`` call their tokenizers): SigLIP and SigLIP2 pad on the right to
``max_position_embeddings`` (64 for the released checkpoints; the pooled token is the last position, so padding
is part of the model), CLIP pads on the right to the longest prompt. SigLIP2 was trained on lower-cased text and
its Gemma tokenizer does not lower-case (SigLIP's sentencepiece tokenizer and CLIP's do it themselves), so a
SigLIP2 checkpoint's prompts are lower-cased first. The padding side is set here, not taken from the tokenizer:
transformers 5 gives Gemma's tokenizer (that of SigLIP2's fixed-resolution checkpoints) ``padding_side="left"``.

Which published model a checkpoint is (``checkpoint_identity``) is read from the snapshot itself, not from
``model_type``: SigLIP2's fixed-resolution checkpoints are ``model_type: siglip`` and load with the ``siglip``
family, but carry Gemma's tokenizer and a ``siglip2`` name. Tables label rows with it (``HFBackbone.label``).
Outputs are on the backbone's device in its dtype.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .base import Backbone, BackboneDims, BackboneError

logger = logging.getLogger(__name__)

FAMILY_LABELS = {"siglip2": "SigLIP2", "siglip": "SigLIP", "clip": "CLIP"}  # how tables name each identity
# Tokenizer classes of SigLIP2 checkpoints: Gemma's (fixed resolution, model_type siglip) and transformers' own.
SIGLIP2_TOKENIZERS = ("GemmaTokenizer", "GemmaTokenizerFast", "Siglip2Tokenizer", "Siglip2TokenizerFast")


def checkpoint_identity(model_type: str, tokenizer: Any, name_or_path: str | Path) -> str:
    """The published model family a checkpoint belongs to: ``siglip2`` (NaFlex, or fixed resolution: a
    ``model_type: siglip`` snapshot with Gemma's tokenizer or ``siglip2`` in its name), ``siglip`` or ``clip``."""
    if model_type == "siglip" and (
        type(tokenizer).__name__ in SIGLIP2_TOKENIZERS or "siglip2" in str(name_or_path).lower()
    ):
        return "siglip2"
    return model_type


@dataclass(frozen=True)
class TextPreprocessing:
    """How a checkpoint's own processor turns prompts into tokens (what ``Backbone.tokenize`` and the policies'
    tokenizer step both apply)."""

    max_length: int  # the text tower's positions (64 for the released SigLIP / SigLIP2 checkpoints)
    padding: str  # "max_length" (SigLIP, SigLIP2: pooled at the last position) or "longest" (CLIP: pooled at EOS)
    padding_side: str = "right"  # big_vision and OpenAI pad after the text; transformers 5's Gemma default is left
    lowercase: bool = False  # SigLIP2 was trained on lower-cased text; its Gemma tokenizer does not lower-case

    def apply(self, texts: list[str]) -> list[str]:
        """``texts`` as the model saw text in training (lower-cased where it was)."""
        return [t.lower() for t in texts] if self.lowercase else list(texts)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def text_preprocessing(identity: str, padding: str, max_length: int) -> TextPreprocessing:
    """The ``TextPreprocessing`` of a checkpoint of ``identity`` (``checkpoint_identity``) whose family pads
    with ``padding`` to ``max_length`` positions."""
    return TextPreprocessing(
        max_length=int(max_length), padding=padding, padding_side="right", lowercase=identity == "siglip2"
    )


def as_channels_first(images: torch.Tensor | np.ndarray) -> tuple[torch.Tensor, bool]:
    """``images`` as a (B, 3, H, W) tensor and whether it holds uint8 0..255 (else float in [0, 1]).

    Accepts LeRobot's float CHW in [0, 1] and the env's uint8 HWC, batched or single."""
    tensor = torch.from_numpy(np.ascontiguousarray(images)) if isinstance(images, np.ndarray) else images
    if not isinstance(tensor, torch.Tensor):
        raise BackboneError(f"images: expected a torch.Tensor or numpy array, found {type(images).__name__}")
    if tensor.ndim == 3:
        tensor = tensor.unsqueeze(0)
    is_uint8 = tensor.dtype == torch.uint8
    if tensor.ndim != 4 or not (is_uint8 or tensor.is_floating_point()):
        raise BackboneError(
            f"images: expected float (B, 3, H, W) in [0, 1] or uint8 (B, H, W, 3), found dtype "
            f"{tensor.dtype} shape {tuple(tensor.shape)}"
        )
    if tensor.shape[1] != 3 and tensor.shape[-1] == 3:
        tensor = tensor.permute(0, 3, 1, 2)
    elif tensor.shape[1] != 3:
        raise BackboneError(
            f"images: expected 3 colour channels (B, 3, H, W) or (B, H, W, 3), found shape {tuple(tensor.shape)}"
        )
    if not is_uint8 and tensor.numel() and float(tensor.amax()) > 1.0 + 1e-3:
        raise BackboneError(
            f"images: float images must be in [0, 1] (LeRobot's convention), found max "
            f"{float(tensor.amax()):.1f}; pass uint8 for 0..255 pixels"
        )
    return tensor, is_uint8


class HFBackbone(Backbone):
    """A frozen ``transformers`` dual encoder with its image processor and tokenizer (one family subclasses it)."""

    model_class_names: tuple[str, ...] = ()  # the ``transformers`` classes this family wraps
    text_padding: str = "max_length"  # the tokenizer's padding strategy for this family ("max_length"/"longest")

    def __init__(
        self, model: Any, image_processor: Any, tokenizer: Any, name_or_path: str, identity: str | None = None
    ) -> None:
        super().__init__()
        if type(model).__name__ not in self.model_class_names:
            raise BackboneError(
                f"{name_or_path}: family {self.family!r} expects a model of class "
                f"{' or '.join(self.model_class_names)}, found {type(model).__name__}"
            )
        # Outside the module tree (not a registered submodule): a policy holding this backbone never puts its
        # weights in its state_dict (checkpoints), parameters() (optimizers) or train(); _apply still moves it.
        object.__setattr__(self, "model", model)
        self.image_processor = image_processor
        self.tokenizer = tokenizer
        self.name_or_path = str(name_or_path)
        # The published model this is (tables label rows with it); lcla's shipped backbones pass their own name.
        self.identity = identity or checkpoint_identity(self.family, tokenizer, name_or_path)
        self.text = text_preprocessing(
            self.identity, self.text_padding, model.config.text_config.max_position_embeddings
        )
        self.model.eval()
        self.model.requires_grad_(False)
        self._weights_hash: str | None = None
        self.dims = self._dims()

    # --- frozen
    def train(self, mode: bool = True) -> HFBackbone:
        """Stays in eval mode whatever a parent module asks (a frozen backbone has no training mode)."""
        self.model.eval()
        return super().train(False)

    def _apply(self, fn: Any, recurse: bool = True) -> HFBackbone:
        # .to(device) / .to(dtype) / .cuda() of this backbone or of a policy holding it reach the hidden model
        self.model._apply(fn, recurse)
        return super()._apply(fn, recurse)

    @property
    def device(self) -> torch.device:
        return next(self.model.parameters()).device

    @property
    def dtype(self) -> torch.dtype:
        return next(self.model.parameters()).dtype

    # --- images
    def preprocess_images(self, images: torch.Tensor | np.ndarray) -> dict[str, torch.Tensor]:
        """The model's own image processor on ``images`` (never rescaling float input twice), on the device."""
        from transformers.image_processing_backends import TorchvisionBackend

        pixels, is_uint8 = as_channels_first(images)
        kwargs: dict[str, Any] = {"return_tensors": "pt", "input_data_format": "channels_first"}
        if not is_uint8:
            kwargs["do_rescale"] = False  # already in [0, 1]: the processor's 1/255 would apply twice
        if isinstance(self.image_processor, TorchvisionBackend):
            batch = self.image_processor(images=list(pixels), device=self.device, **kwargs)
        else:  # the PIL backend works on CPU arrays
            batch = self.image_processor(images=[p.cpu().numpy() for p in pixels], **kwargs)
        return {k: v.to(self.device, self.dtype if v.is_floating_point() else v.dtype) for k, v in batch.items()}

    def encode_images(self, images: torch.Tensor | np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        with torch.no_grad():
            return self._encode_pixels(self.preprocess_images(images))

    # --- text
    def tokenize(self, texts: list[str]) -> dict[str, torch.Tensor]:
        """Tokens of ``texts`` as the checkpoint's own processor makes them (``self.text``)."""
        if isinstance(texts, str) or not all(isinstance(t, str) for t in texts):
            raise BackboneError(f"texts: expected a list of strings, found {type(texts).__name__}")
        text = self.text
        tokens = self.tokenizer(
            text.apply(texts),
            return_tensors="pt",
            truncation=True,
            max_length=text.max_length,
            padding=text.padding,
            padding_side=text.padding_side,
        )
        return {k: v.to(self.device) for k, v in tokens.items() if k in ("input_ids", "attention_mask")}

    def encode_text(self, texts: list[str]) -> tuple[torch.Tensor, torch.Tensor]:
        with torch.no_grad():
            return self._encode_tokens(self.tokenize(texts))

    def encode_tokens(
        self, input_ids: torch.Tensor, attention_mask: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        tokens = {"input_ids": input_ids.to(self.device, torch.long)}
        if attention_mask is not None:
            tokens["attention_mask"] = attention_mask.to(self.device, torch.long)
        with torch.no_grad():
            return self._encode_tokens(tokens)

    # --- identity
    def weights_hash(self) -> str:
        """SHA-256 over every tensor of the state dict (name, dtype, shape, bytes) in name order."""
        if self._weights_hash is None:
            digest = hashlib.sha256()
            for name, tensor in sorted(self.model.state_dict().items()):
                data = tensor.detach().cpu().contiguous().reshape(-1)
                digest.update(f"{name}|{data.dtype}|{tuple(data.shape)}|".encode())
                digest.update(data.view(torch.uint8).numpy().tobytes() if data.numel() else b"")
            self._weights_hash = digest.hexdigest()
        return self._weights_hash

    def fingerprint(self) -> str:
        """Everything that decides the features: model config, image processor config and weights (hex digest)."""
        import json

        payload = {
            "config": self.model.config.to_dict(),
            "image_processor": self.image_processor.to_dict(),
            "weights": self.weights_hash(),
        }
        return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()

    @property
    def label(self) -> str:
        """How tables name this backbone: its identity and checkpoint, e.g. ``SigLIP2 (siglip2-base-patch16-224)``."""
        name = Path(self.name_or_path.rstrip("/")).name or self.name_or_path
        kind = FAMILY_LABELS.get(self.identity)
        return f"{kind} ({name})" if kind else f"{name} ({FAMILY_LABELS[self.family]} architecture)"

    def extra_repr(self) -> str:
        return (
            f"family={self.family!r}, identity={self.identity!r}, name_or_path={self.name_or_path!r}, dims={self.dims}"
        )

    # --- per family
    def _dims(self) -> BackboneDims:
        raise NotImplementedError

    def _encode_pixels(self, pixels: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        raise NotImplementedError

    def _encode_tokens(self, tokens: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        raise NotImplementedError


class SiglipBackbone(HFBackbone):
    """SigLIP and SigLIP2 fixed-resolution (``model_type`` ``siglip``; SigLIP2 brings a Gemma tokenizer).

    patches: vision ``last_hidden_state``; pooled image: the MAP head. T: last-token text state before
    ``head``; pooled text: ``head(T)``."""

    family = "siglip"
    model_class_names = ("SiglipModel",)

    def _dims(self) -> BackboneDims:
        vision, text = self.model.config.vision_config, self.model.config.text_config
        return BackboneDims(
            image_dim=vision.hidden_size,
            num_patches=(vision.image_size // vision.patch_size) ** 2,
            text_dim=text.hidden_size,
            embed_dim=text.projection_size,
        )

    text_padding = "max_length"  # the pooled token is the last position: trained with full padding

    def _encode_pixels(self, pixels: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.model.vision_model(pixel_values=pixels["pixel_values"])
        return out.last_hidden_state, out.pooler_output

    def _encode_tokens(self, tokens: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.model.text_model(**tokens)
        return out.last_hidden_state[:, -1, :], out.pooler_output  # pooler_output == head(last token)


class Siglip2Backbone(SiglipBackbone):
    """SigLIP2 NaFlex (``model_type`` ``siglip2``): native aspect ratio up to the processor's ``max_num_patches``.

    N is fixed at ``max_num_patches``; tokens past an image's own patch count are padding and set to 0.
    Text as SigLIP."""

    family = "siglip2"
    model_class_names = ("Siglip2Model",)

    def _dims(self) -> BackboneDims:
        vision, text = self.model.config.vision_config, self.model.config.text_config
        return BackboneDims(
            image_dim=vision.hidden_size,
            num_patches=int(self.image_processor.max_num_patches),
            text_dim=text.hidden_size,
            embed_dim=text.projection_size,
        )

    def _encode_pixels(self, pixels: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        mask = pixels["pixel_attention_mask"]
        out = self.model.vision_model(
            pixel_values=pixels["pixel_values"], pixel_attention_mask=mask, spatial_shapes=pixels["spatial_shapes"]
        )
        return out.last_hidden_state * mask.unsqueeze(-1).to(out.last_hidden_state.dtype), out.pooler_output


class ClipBackbone(HFBackbone):
    """CLIP (``model_type`` ``clip``). patches: vision ``last_hidden_state[:, 1:]`` (CLS dropped); pooled image:
    ``visual_projection`` of the post-LN CLS. T: the EOS token's final-LN state; pooled text: ``text_projection(T)``."""

    family = "clip"
    model_class_names = ("CLIPModel",)

    def _dims(self) -> BackboneDims:
        config = self.model.config
        vision = config.vision_config
        return BackboneDims(
            image_dim=vision.hidden_size,
            num_patches=(vision.image_size // vision.patch_size) ** 2,
            text_dim=config.text_config.hidden_size,
            embed_dim=config.projection_dim,
        )

    text_padding = "longest"  # causal text tower pooled at EOS: padding after it changes nothing

    def _encode_pixels(self, pixels: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.model.vision_model(pixel_values=pixels["pixel_values"])
        return out.last_hidden_state[:, 1:, :], self.model.visual_projection(out.pooler_output)

    def _encode_tokens(self, tokens: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.model.text_model(**tokens)
        return out.pooler_output, self.model.text_projection(out.pooler_output)


FAMILIES: dict[str, type[HFBackbone]] = {cls.family: cls for cls in (SiglipBackbone, Siglip2Backbone, ClipBackbone)}
