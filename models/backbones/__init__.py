"""Frozen vision-language backbones (SigLIP / SigLIP2 / CLIP) and the embedding cache.

Importing this package imports nothing heavy: each name below loads its module (and torch,
transformers) on first use, so CLIs that import it keep ``--help`` fast.

* ``load_backbone(name_or_path, family=None, device="cpu", dtype="float32") -> Backbone``
  (``loading.py``); ``Backbone``, ``BackboneDims``, ``BackboneError`` (``base.py``);
  ``FAMILIES`` (``families.py``, which also documents which tensor is ``T`` per family).
* ``save_tiny_backbone(directory, family)`` (``tiny.py``): tiny random checkpoints for tests.
* ``lcla-tiny``, the shipped default (``checkpoints/lcla-tiny``, docs/lcla_tiny.md): its corpus
  (``corpus.py``, ``views.py``), ``lcla-pretrain-backbone`` (``pretrain.py``), ``lcla-backbone-probe`` (``probe.py``).
* ``EmbeddingCache`` (``cache.py``): memory-mapped fp16 image features and per-prompt text features.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "Backbone": "base",
    "BackboneDims": "base",
    "BackboneError": "base",
    "FAMILIES": "families",
    "HFBackbone": "families",
    "load_backbone": "loading",
    "resolve_snapshot": "loading",
    "tokenizer_step_settings": "loading",
    "save_tiny_backbone": "tiny",
    "EmbeddingCache": "cache",
    "CacheError": "cache",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
