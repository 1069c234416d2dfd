"""Tiny random-weight backbones of every family, written as real checkpoints (for tests and smoke runs).

``save_tiny_backbone(directory, family)`` builds a tiny ``transformers`` config of the family, trains a
small tokenizer with the ``tokenizers`` library on a few prompt strings (wrapped as a
``PreTrainedTokenizerFast`` with the family's special tokens), and ``save_pretrained``s model (safetensors),
image processor and tokenizer. ``load_backbone(directory)`` then takes exactly the code path a downloaded
checkpoint takes. The weights are random: the features mean nothing, only their shapes and plumbing do.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from .base import BackboneError

FAMILY_NAMES = ("siglip", "siglip2", "clip")

# A few navigation prompts for the tokenizer's vocabulary; lowercase letters and digits are in the
# alphabet too, so any lowercase prompt tokenises (into pieces) without unknown tokens.
DEFAULT_PROMPTS: tuple[str, ...] = (
    "go to the red armchair",
    "find the tall shelf on the left",
    "navigate to the plant",
    "move to the blue sofa next to the table",
    "walk to the lamp on the right",
    "reach the green chair",
)

# Special tokens as each family's own tokenizer names them: (pad, eos, bos or None, unk); SigLIP2 fixed
# resolution (model_type siglip) uses SigLIP2's Gemma tokens.
SPECIAL_TOKENS = {
    "siglip": ("</s>", "</s>", None, "<unk>"),  # SigLIP's sentencepiece: pads with </s>, appends </s>
    "siglip2": ("<pad>", "<eos>", "<bos>", "<unk>"),  # Gemma: <bos> first, <eos> last
    "clip": ("<|endoftext|>", "<|endoftext|>", "<|startoftext|>", "<|endoftext|>"),
}


def train_tokenizer(
    specials: tuple[str, str, str | None, str],
    prompts: tuple[str, ...] | list[str],
    vocab_size: int = 256,
    max_length: int = 16,
) -> Any:
    """A BPE tokenizer trained on ``prompts`` as a ``PreTrainedTokenizerFast``; ``specials``: (pad, eos, bos, unk)."""
    from tokenizers import Tokenizer, decoders, models, normalizers, pre_tokenizers, processors, trainers
    from transformers import PreTrainedTokenizerFast

    pad, eos, bos, unk = specials
    specials = list(dict.fromkeys([pad, unk, eos] + ([bos] if bos else [])))
    tokenizer = Tokenizer(models.BPE(unk_token=unk))
    tokenizer.normalizer = normalizers.Lowercase()
    tokenizer.pre_tokenizer = pre_tokenizers.Metaspace()
    tokenizer.decoder = decoders.Metaspace()
    trainer = trainers.BpeTrainer(
        vocab_size=vocab_size,
        special_tokens=specials,
        show_progress=False,
        initial_alphabet=list("abcdefghijklmnopqrstuvwxyz0123456789\u2581"),
    )
    tokenizer.train_from_iterator(list(prompts), trainer)
    single = (f"{bos} " if bos else "") + f"$A {eos}"
    tokenizer.post_processor = processors.TemplateProcessing(
        single=single,
        special_tokens=[(t, tokenizer.token_to_id(t)) for t in dict.fromkeys([eos] + ([bos] if bos else []))],
    )
    return PreTrainedTokenizerFast(
        tokenizer_object=tokenizer,
        pad_token=pad,
        eos_token=eos,
        bos_token=bos,
        unk_token=unk,
        model_max_length=max_length,
    )


def train_gemma_tokenizer(prompts: tuple[str, ...] | list[str], vocab_size: int = 256, max_length: int = 16) -> Any:
    """Gemma's tokenizer format (what SigLIP2's fixed-resolution checkpoints ship: transformers'
    ``GemmaTokenizer``, ``<bos>`` first, ``<eos>`` last, no lower-casing, transformers 5's ``padding_side="left"``)
    with a BPE vocabulary trained on ``prompts``. Its alphabet is lower-case, so an upper-case letter is
    ``<unk>``: only a caller that lower-cases (as SigLIP2's training did) gets every word."""
    import json

    from tokenizers import Tokenizer, models, normalizers, pre_tokenizers, trainers
    from transformers.models.gemma import GemmaTokenizer

    specials = ["<pad>", "<eos>", "<bos>", "<unk>", "<mask>"]  # Gemma's ids 0..4
    bpe = Tokenizer(models.BPE(unk_token="<unk>"))
    bpe.normalizer = normalizers.Replace(" ", "\u2581")
    bpe.pre_tokenizer = pre_tokenizers.Split(pattern="\u2581", behavior="merged_with_next")
    trainer = trainers.BpeTrainer(
        vocab_size=vocab_size,
        special_tokens=specials,
        show_progress=False,
        initial_alphabet=list("abcdefghijklmnopqrstuvwxyz0123456789\u2581"),
    )
    bpe.train_from_iterator(list(prompts), trainer)
    trained = json.loads(bpe.to_str())["model"]
    merges = [tuple(m) if isinstance(m, list) else tuple(m.split(" ")) for m in trained["merges"]]
    return GemmaTokenizer(
        vocab=trained["vocab"], merges=merges, add_bos_token=True, add_eos_token=True, model_max_length=max_length
    )


def train_sentencepiece_tokenizer(
    prompts: tuple[str, ...] | list[str], vocab_size: int = 128, max_length: int = 16
) -> Any:
    """SigLIP's own tokenizer format (a sentencepiece unigram ``spiece.model``, ``SiglipTokenizer``) on ``prompts``."""
    import io
    import tempfile

    import sentencepiece
    from transformers import SiglipTokenizer

    model = io.BytesIO()
    sentencepiece.SentencePieceTrainer.train(
        sentence_iterator=iter(prompts),
        model_writer=model,
        vocab_size=vocab_size,
        model_type="unigram",
        pad_id=0,
        eos_id=1,
        unk_id=2,
        bos_id=-1,
        pad_piece="<pad>",
        eos_piece="</s>",
        unk_piece="<unk>",
        hard_vocab_limit=False,
        minloglevel=2,
    )
    with tempfile.TemporaryDirectory() as tmp:
        vocab_file = Path(tmp) / "spiece.model"
        vocab_file.write_bytes(model.getvalue())
        return SiglipTokenizer(vocab_file=str(vocab_file), model_max_length=max_length)


def tiny_config(
    family: str,
    vocab_size: int,
    special_ids: dict[str, int | None],
    image_size: int = 32,
    patch_size: int = 8,
    hidden_size: int = 32,
    num_layers: int = 2,
    num_heads: int = 2,
    max_length: int = 16,
    mlp_ratio: int = 2,
) -> Any:
    """A tiny ``transformers`` config of ``family`` (text and vision towers of the same width)."""
    from transformers import CLIPConfig, SiglipConfig
    from transformers.models.siglip2 import Siglip2Config

    tower = {
        "hidden_size": hidden_size,
        "intermediate_size": mlp_ratio * hidden_size,
        "num_hidden_layers": num_layers,
        "num_attention_heads": num_heads,
    }
    text = {**tower, "vocab_size": vocab_size, "max_position_embeddings": max_length, **special_ids}
    if family == "siglip":
        return SiglipConfig(
            text_config=text, vision_config={**tower, "image_size": image_size, "patch_size": patch_size}
        )
    if family == "siglip2":
        return Siglip2Config(
            text_config=text,
            vision_config={**tower, "patch_size": patch_size, "num_patches": (image_size // patch_size) ** 2},
        )
    return CLIPConfig(
        text_config=text,
        vision_config={**tower, "image_size": image_size, "patch_size": patch_size},
        projection_dim=hidden_size,
    )


def tiny_image_processor(family: str, image_size: int = 32, patch_size: int = 8) -> Any:
    from transformers import CLIPImageProcessor, SiglipImageProcessor
    from transformers.models.siglip2 import Siglip2ImageProcessor

    if family == "siglip":
        return SiglipImageProcessor(size={"height": image_size, "width": image_size})
    if family == "siglip2":
        return Siglip2ImageProcessor(patch_size=patch_size, max_num_patches=(image_size // patch_size) ** 2)
    return CLIPImageProcessor(size={"shortest_edge": image_size}, crop_size={"height": image_size, "width": image_size})


def save_tiny_backbone(
    directory: str | os.PathLike,
    family: str = "siglip",
    image_size: int = 32,
    patch_size: int = 8,
    hidden_size: int = 32,
    num_layers: int = 2,
    num_heads: int = 2,
    max_length: int = 16,
    prompts: tuple[str, ...] | list[str] = DEFAULT_PROMPTS,
    seed: int = 0,
    tokenizer: str = "bpe",
    mlp_ratio: int = 2,
) -> Path:
    """Write a tiny random ``family`` backbone (model, image processor, tokenizer) to ``directory``; return it.

    ``family`` is a ``model_type``: ``siglip`` (SigLIP / SigLIP2 fixed resolution), ``siglip2`` (NaFlex)
    or ``clip``. ``tokenizer``: ``bpe`` (a ``tokenizers`` BPE saved as ``PreTrainedTokenizerFast`` with the
    family's special tokens, the format of CLIP's tokenizer and of ``lcla-tiny``); for ``siglip`` only,
    ``gemma`` (transformers' ``GemmaTokenizer`` over a trained BPE, as SigLIP2 fixed resolution ships:
    ``train_gemma_tokenizer``) or ``sentencepiece`` (SigLIP's ``spiece.model`` read by ``SiglipTokenizer``).
    ``mlp_ratio``: each layer's MLP width over ``hidden_size`` (the released models: 4). Same arguments and seed
    give the same weights."""
    import torch
    from transformers import AutoModel

    if family not in FAMILY_NAMES:
        raise BackboneError(f"family: unknown backbone family {family!r}, expected one of {list(FAMILY_NAMES)}")
    if image_size % patch_size:
        raise BackboneError(f"image_size: {image_size} is not a multiple of patch_size {patch_size}")
    if tokenizer not in ("bpe", "gemma", "sentencepiece") or tokenizer != "bpe" and family != "siglip":
        raise BackboneError(
            f"tokenizer: expected 'bpe' (any family), 'gemma' or 'sentencepiece' (siglip only), "
            f"found {tokenizer!r} for family {family!r}"
        )
    directory = Path(directory)
    specials = SPECIAL_TOKENS["siglip2" if tokenizer == "gemma" else family]
    if tokenizer == "sentencepiece":
        text_tokenizer = train_sentencepiece_tokenizer(prompts, max_length=max_length)
    elif tokenizer == "gemma":
        text_tokenizer = train_gemma_tokenizer(prompts, max_length=max_length)
    else:
        text_tokenizer = train_tokenizer(specials, prompts, max_length=max_length)
    special_ids = {
        f"{role}_token_id": text_tokenizer.convert_tokens_to_ids(tok) if tok else None
        for role, tok in zip(("pad", "eos", "bos"), specials[:3], strict=True)
    }
    config = tiny_config(
        family,
        len(text_tokenizer),
        special_ids,
        image_size,
        patch_size,
        hidden_size,
        num_layers,
        num_heads,
        max_length,
        mlp_ratio,
    )
    torch.manual_seed(seed)
    model = AutoModel.from_config(config)
    model.save_pretrained(directory)
    tiny_image_processor(family, image_size, patch_size).save_pretrained(directory)
    text_tokenizer.save_pretrained(directory)
    return directory


# SigLIP2 base (google/siglip2-base-patch16-224, the paper's backbone): 768 wide, 12 layers of 12 heads, MLP 3072,
# 224^2 images in 16^2 patches (196 tokens), 64 text positions, Gemma's tokenizer (model_type siglip).
SIGLIP2_BASE = {
    "image_size": 224,
    "patch_size": 16,
    "hidden_size": 768,
    "num_layers": 12,
    "num_heads": 12,
    "max_length": 64,
    "mlp_ratio": 4,
}


def save_siglip2_base_sized(
    directory: str | os.PathLike, num_layers: int = SIGLIP2_BASE["num_layers"], seed: int = 0
) -> Path:
    """A random-weight model of SigLIP2 base's shapes (``SIGLIP2_BASE``; ``num_layers`` per tower may be fewer for
    slow machines) with a Gemma tokenizer made offline, saved as a snapshot: what
    ``google/siglip2-base-patch16-224`` loads as, to time and test the paper's path without its weights. The
    vocabulary is the tokenizer's few hundred pieces, not Gemma's 256k, so the text embedding is tiny."""
    return save_tiny_backbone(
        directory, "siglip", seed=seed, tokenizer="gemma", **{**SIGLIP2_BASE, "num_layers": num_layers}
    )
