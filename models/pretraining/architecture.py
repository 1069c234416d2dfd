"""``lcla-tiny``'s architecture and tokenizer: ``TinyModelConfig`` (a ``SiglipConfig`` with both towers one width),
a freshly initialised ``SiglipModel`` with SigLIP's initial temperature and bias, its image processor, and the BPE
tokenizer trained on the corpus's captions, every corpus room's prompt set and the catalogue's words.
``lcla-pretrain-backbone`` (``pretrain.py``) builds both and trains the model; docs/lcla_tiny.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .corpus import corpus_texts


@dataclass
class TinyModelConfig:
    """The SigLIP architecture of ``lcla-tiny`` (``transformers.SiglipConfig``): both towers one width."""

    image_size: int = 112  # px, model input side (the corpus's image_size)
    patch_size: int = 16  # px: (112 / 16)^2 = 49 patch tokens
    hidden_size: int = 128  # width of both towers and of the pooled embeddings
    intermediate_size: int = 512  # MLP width
    num_heads: int = 2  # attention heads per layer
    vision_layers: int = 4  # vision transformer layers
    text_layers: int = 3  # text transformer layers
    max_length: int = 32  # text tokens (SigLIP pads every text to this; its pooled token is the last)
    vocab_size: int = 1024  # BPE vocabulary of the trained tokenizer


def build_tokenizer(texts: list[str], cfg: TinyModelConfig) -> Any:
    """The BPE tokenizer (SigLIP's special tokens) trained on ``texts`` as a ``PreTrainedTokenizerFast``."""
    from models.backbones.tiny import SPECIAL_TOKENS, train_tokenizer

    return train_tokenizer(SPECIAL_TOKENS["siglip"], texts, vocab_size=cfg.vocab_size, max_length=cfg.max_length)


def tokenizer_texts(records: list[dict[str, Any]], seeds: list[int]) -> list[str]:
    """Captions, the prompt set of every corpus room, and the catalogue's category and colour words."""
    from recorders.prompts import room_prompt_set
    from recorders.sim.catalogue import load_catalogue
    from recorders.sim.procedural import procedural_room

    texts = corpus_texts(records)
    for seed in seeds:
        for goal in room_prompt_set(procedural_room(seed))["goals"].values():
            texts += [p["text"] for p in goal["prompts"]]
    catalogue = load_catalogue()
    words = [c.name.replace("_", " ") for c in catalogue.categories + catalogue.clutter]
    colors = sorted({color for c in catalogue.categories for color in c.colors})
    texts += words + colors + [f"{color} {word}" for color in colors for word in words]
    return texts


def tiny_siglip_config(cfg: TinyModelConfig, tokenizer: Any) -> Any:
    from transformers import SiglipConfig

    tower = {
        "hidden_size": cfg.hidden_size,
        "intermediate_size": cfg.intermediate_size,
        "num_attention_heads": cfg.num_heads,
    }
    pad = tokenizer.convert_tokens_to_ids(tokenizer.pad_token)
    eos = tokenizer.convert_tokens_to_ids(tokenizer.eos_token)
    text = {
        **tower,
        "num_hidden_layers": cfg.text_layers,
        "vocab_size": len(tokenizer),
        "max_position_embeddings": cfg.max_length,
        "pad_token_id": pad,
        "eos_token_id": eos,
        "bos_token_id": None,
        "projection_size": cfg.hidden_size,
    }
    vision = {
        **tower,
        "num_hidden_layers": cfg.vision_layers,
        "image_size": cfg.image_size,
        "patch_size": cfg.patch_size,
    }
    return SiglipConfig(text_config=text, vision_config=vision)


def new_model(cfg: TinyModelConfig, tokenizer: Any, seed: int) -> Any:
    """A freshly initialised ``SiglipModel`` with SigLIP's initial temperature and bias."""
    import torch
    from transformers import SiglipModel

    torch.manual_seed(seed)
    model = SiglipModel(tiny_siglip_config(cfg, tokenizer))
    with torch.no_grad():
        model.logit_scale.fill_(math.log(10.0))
        model.logit_bias.fill_(-10.0)
    return model


def image_processor(cfg: TinyModelConfig) -> Any:
    from transformers import SiglipImageProcessor

    return SiglipImageProcessor(size={"height": cfg.image_size, "width": cfg.image_size})
