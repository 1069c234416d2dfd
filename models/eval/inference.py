"""Faster forms of the frozen backbone's own layers for evaluation: the same function to float rounding.

``speed_up_backbone(backbone)`` rewrites, in place, the layers of a ``transformers`` vision tower whose CPU
kernels cost far more than their arithmetic (measured at batch 8 of 128^2 images, one torch thread). Which class
gets which form is the registry ``fast_forms()``, one ``FastForm`` per entry, each matched by the class itself
(``type(module) is stock``: never a subclass, never a class name):

* ``gelu_tanh``: transformers' ``GELUTanh`` (SigLIP's ``gelu_pytorch_tanh``): torch's tanh-approximate GELU runs
  ~4x slower than its erf GELU on CPU. ``0.5 x (1 + tanh(u)) = x sigmoid(2u)``, so ``SigmoidGELUTanh`` computes it
  as ``x * sigmoid(x (2c + 2c * 0.044715 x^2))`` (c = sqrt(2/pi)) in four in-place passes and one sigmoid;
* ``patch_conv``: torch's ``Conv2d`` whose kernel equals its stride (a ViT's patch embedding): as one GEMM over
  the image's non-overlapping patches (``PatchwiseConv2d``), where oneDNN's convolution took ~1.6x as long;
* ``fused_qkv``: SigLIP's vision ``SiglipAttention``: its three q / k / v projections as one GEMM
  (``FusedQKVAttention``), then SDPA as before (1.71 -> 1.53 ms per layer).

``encode_images(backbone, images, pooled)`` is ``backbone.encode_images`` with two shortcuts, bit for bit the same
tensors: the pixels of a resize-rescale-normalise processor (SigLIP's) from one channels-last uint8 resize
(``pixel_values``), and, for the policies that never read the pooled image (LCLAA, LCBC:
``reads_pooled_image = False``), a SigLIP backbone's patch tokens without its attention-pooling (MAP) head
(~2 ms per call of 8, ~7 % of the benchmark's vision tower).

The rewrites keep the module's parameters (the very tensors: ``state_dict``, ``weights_hash`` and the embedding
cache's fingerprint are unchanged) and fall back to the original computation where autograd records
(``torch.is_grad_enabled()`` and an input that requires grad), so a backbone used for training afterwards
computes exactly as before. ``PolicyAgent`` applies them (every ``num_envs``, the one-env loop too) unless
``lcla-eval --fast_backbone=false`` (then the backbone runs transformers' own modules and ``encode_images``);
tests compare each form with its stock module, and every family's rewritten backbone, and a policy's actions, with
the original's (``tests/models/eval/test_inference.py``).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

__all__ = [
    "FastForm",
    "FusedQKVAttention",
    "PatchwiseConv2d",
    "SigmoidGELUTanh",
    "encode_images",
    "fast_forms",
    "pixel_values",
    "speed_up_backbone",
]

_TWO_C = 2.0 * math.sqrt(2.0 / math.pi)  # 2 sqrt(2 / pi)


class SigmoidGELUTanh(nn.Module):
    """GELU with the tanh approximation, 0.5 x (1 + tanh(c (x + 0.044715 x^3))), as x sigmoid(2 c (...))."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if torch.is_grad_enabled() and x.requires_grad:
            return F.gelu(x, approximate="tanh")
        u = x * x
        u.mul_(_TWO_C * 0.044715).add_(_TWO_C).mul_(x)  # 2c (x + 0.044715 x^3)
        return u.sigmoid_().mul_(x)


class PatchwiseConv2d(nn.Conv2d):
    """A ``Conv2d`` with kernel = stride, no padding, dilation or groups (a ViT's patch embedding), as one GEMM of
    the flattened patches with the flattened kernel; the result (B, C_out, H / p, W / p) as the convolution's."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        (ph, pw), (_, _, height, width) = self.kernel_size, x.shape
        if (torch.is_grad_enabled() and x.requires_grad) or height % ph or width % pw:
            return super().forward(x)
        batch, channels = x.shape[:2]
        gh, gw = height // ph, width // pw
        patches = x.reshape(batch, channels, gh, ph, gw, pw).permute(0, 2, 4, 1, 3, 5).reshape(batch * gh * gw, -1)
        out = F.linear(patches, self.weight.reshape(self.out_channels, -1), self.bias)  # (B * gh * gw, C_out)
        return out.view(batch, gh, gw, self.out_channels).permute(0, 3, 1, 2)


class FusedQKVAttention:
    """Mixed in before SigLIP's ``SiglipAttention`` (a vision layer's self-attention, no mask): Q, K and V from
    one GEMM with the three projections' weights stacked (cached, rebuilt when a weight changes), then SDPA and
    ``out_proj`` as transformers' SDPA path computes them; anything else (a mask, training, autograd) runs the
    original ``forward``."""

    def forward(self, hidden_states: torch.Tensor, attention_mask: torch.Tensor | None = None, **kwargs: Any):
        if (
            attention_mask is not None
            or self.training
            or self.is_causal
            or kwargs.get("output_attentions")
            or (torch.is_grad_enabled() and hidden_states.requires_grad)
        ):
            return super().forward(hidden_states, attention_mask, **kwargs)
        weight, bias = self._stacked_qkv()
        batch, tokens, _ = hidden_states.shape
        qkv = F.linear(hidden_states, weight, bias).view(batch, tokens, 3, self.num_heads, self.head_dim)
        q, k, v = qkv.permute(2, 0, 3, 1, 4)  # each (B, heads, N, head_dim)
        out = F.scaled_dot_product_attention(q, k, v, scale=self.scale)
        return self.out_proj(out.transpose(1, 2).reshape(batch, tokens, -1)), None

    def _stacked_qkv(self) -> tuple[torch.Tensor, torch.Tensor]:
        projections = (self.q_proj, self.k_proj, self.v_proj)
        key = tuple((p.weight.data_ptr(), p.weight._version, p.bias.data_ptr(), p.bias._version) for p in projections)
        cached = self.__dict__.get("_lcla_qkv")
        if cached is None or cached[0] != key:
            cached = (
                key,
                torch.cat([p.weight for p in projections]).detach(),
                torch.cat([p.bias for p in projections]).detach(),
            )
            self.__dict__["_lcla_qkv"] = cached  # a plain attribute: not in state_dict, parameters() or _apply
        return cached[1], cached[2]


def _fused_siglip_attention(siglip_attention: type) -> type:
    """``SiglipAttention`` with ``FusedQKVAttention``'s forward: the class a vision ``SiglipAttention`` becomes."""

    class FusedQKVSiglipAttention(FusedQKVAttention, siglip_attention):
        pass

    return FusedQKVSiglipAttention


def _has_biased_qkv(module: nn.Module) -> bool:
    """Not causal, and q / k / v / out projections that are biased ``Linear`` layers (what the fused GEMM stacks)."""
    return not getattr(module, "is_causal", True) and all(
        isinstance(getattr(module, n, None), nn.Linear) and getattr(module, n).bias is not None
        for n in ("q_proj", "k_proj", "v_proj", "out_proj")
    )


def _is_patch_conv(module: nn.Module) -> bool:
    return (
        module.kernel_size == module.stride
        and module.padding in ((0, 0), "valid")
        and module.dilation == (1, 1)
        and module.groups == 1
        and module.padding_mode == "zeros"
    )


def _always(module: nn.Module) -> bool:
    return True


@dataclass(frozen=True)
class FastForm:
    """One entry of the registry: a module whose class is exactly ``stock`` (and that ``fits``) gets ``fast``.

    A ``fast`` that subclasses ``stock`` is swapped in as the object's class (the same object, parameters and
    hooks: only ``forward`` differs); any other ``fast`` is a parameterless module, built as ``fast()``, that takes
    the stock module's place."""

    name: str  # the key speed_up_backbone counts it under
    stock: type[nn.Module]  # the class replaced, matched by identity (type(module) is stock)
    fast: type[nn.Module]  # its eval-time form
    fits: Callable[[nn.Module], bool] = _always  # what the form needs of the module beyond its class
    vision_only: bool = False  # only inside the model's vision tower (model.vision_model)

    def apply(self, module: nn.Module) -> nn.Module:
        """``module`` in its fast form: the same object with its class swapped, or the new parameterless module."""
        if issubclass(self.fast, self.stock):
            module.__class__ = self.fast
            return module
        return self.fast()


@functools.cache
def fast_forms() -> tuple[FastForm, ...]:
    """The registry: which ``transformers`` (or torch) class gets which eval-time form (see the module doc)."""
    from transformers.activations import ACT2CLS
    from transformers.models.siglip.modeling_siglip import SiglipAttention

    gelu_tanh = ACT2CLS["gelu_pytorch_tanh"]  # GELUTanh (PytorchGELUTanh in older transformers), by its config name
    return (
        FastForm("gelu_tanh", gelu_tanh, SigmoidGELUTanh),
        FastForm("patch_conv", nn.Conv2d, PatchwiseConv2d, fits=_is_patch_conv),
        FastForm(
            "fused_qkv",
            SiglipAttention,
            _fused_siglip_attention(SiglipAttention),
            fits=_has_biased_qkv,
            vision_only=True,
        ),
    )


def speed_up_backbone(backbone: Any) -> dict[str, int]:
    """Give ``backbone.model``'s modules their forms from ``fast_forms()`` in place (see the module doc); returns how
    many of each registry entry were rewritten. Idempotent: a rewritten module's class is no longer the stock one."""
    forms = fast_forms()
    counts = dict.fromkeys((form.name for form in forms), 0)
    model = getattr(backbone, "model", None)  # a transformers model (HFBackbone); anything else is left as it is
    if not isinstance(model, nn.Module):
        return counts
    for form in forms:
        root = getattr(model, "vision_model", None) if form.vision_only else model
        for parent in list(root.modules()) if isinstance(root, nn.Module) else []:
            for name, child in list(parent.named_children()):
                if type(child) is form.stock and form.fits(child):
                    setattr(parent, name, form.apply(child))
                    counts[form.name] += 1
    return counts


def pixel_values(backbone: Any, images: Any) -> torch.Tensor | None:
    """``backbone.preprocess_images(images)["pixel_values"]``, the same bits, for uint8 (B, H, W, 3) frames and a
    torchvision image processor that resizes to a fixed (height, width), rescales and normalises (SigLIP's): the
    frames resized as one channels-last uint8 batch, then ``(x - mean / r) / (std / r)`` as the processor fuses
    it. The processor stacks the frames channels-first first, where the same resize runs ~3x slower (224 -> 112
    at batch 8: 3.7 ms -> ~1.2 ms per call). None where the processor does anything else (crop, pad, no rescale):
    use the processor."""
    from transformers.image_processing_backends import TorchvisionBackend

    p = getattr(backbone, "image_processor", None)
    size = getattr(p, "size", None)
    if (
        backbone.family not in ("siglip", "clip")
        or not isinstance(p, TorchvisionBackend)
        or not (
            getattr(p, "do_resize", False) and getattr(p, "do_rescale", False) and getattr(p, "do_normalize", False)
        )
        or getattr(p, "do_center_crop", False)
        or getattr(p, "do_pad", False)
        or not getattr(size, "height", None)
        or not getattr(size, "width", None)
    ):
        return None
    frames = torch.from_numpy(images) if not isinstance(images, torch.Tensor) else images
    if frames.dtype != torch.uint8 or frames.ndim != 4 or frames.shape[-1] != 3:
        return None
    import torchvision.transforms.v2.functional as tvF
    from transformers.image_utils import pil_torch_interpolation_mapping

    x = frames.permute(0, 3, 1, 2)  # a channels-last view: no copy
    if tuple(x.shape[-2:]) != (size.height, size.width):
        resample = p.resample if p.resample is not None else tvF.InterpolationMode.BILINEAR
        x = tvF.resize(
            x,
            [size.height, size.width],
            antialias=True,
            interpolation=pil_torch_interpolation_mapping.get(resample, resample),
        )
    scale = 1.0 / p.rescale_factor
    mean = [m * scale for m in _triple(p.image_mean)]
    std = [s * scale for s in _triple(p.image_std)]
    x = tvF.normalize(x.contiguous().to(torch.float32), mean, std)  # contiguous as uint8: ~2x faster than as float
    return x.to(backbone.device, backbone.dtype)


def _triple(value: Any) -> list[float]:
    return [float(v) for v in value] if isinstance(value, (list, tuple)) else [float(value)] * 3


def encode_images(backbone: Any, images: Any, pooled: bool = True) -> tuple[torch.Tensor, torch.Tensor | None]:
    """``backbone.encode_images(images)`` for evaluation: the pixels from ``pixel_values`` where it applies, and
    with ``pooled=False`` a ``siglip`` backbone's patch tokens without its MAP head (embeddings, encoder,
    post-LayerNorm: the same tensors as ``encode_images``' patches; pooled image None). Other families, or a
    processor ``pixel_values`` does not cover, take the backbone's own path."""
    if not hasattr(backbone, "_encode_pixels"):  # not a transformers backbone: its own path
        return backbone.encode_images(images)
    with torch.no_grad():
        fast = pixel_values(backbone, images)
        batch = {"pixel_values": fast} if fast is not None else backbone.preprocess_images(images)
        vision = getattr(backbone.model, "vision_model", None)
        if (
            not pooled
            and backbone.family == "siglip"
            and all(hasattr(vision, n) for n in ("embeddings", "encoder", "post_layernorm"))
        ):
            hidden = vision.encoder(inputs_embeds=vision.embeddings(batch["pixel_values"])).last_hidden_state
            return vision.post_layernorm(hidden), None
        return backbone._encode_pixels(batch)
