"""Frozen vision-language backbones (SigLIP / SigLIP2 / CLIP): the interface and how to load one.

Importing this package imports nothing heavy: each name below loads its module (and torch,
transformers) on first use, so CLIs that import it keep ``--help`` fast.

* ``load_backbone(name_or_path, family=None, device="cpu", dtype="float32") -> Backbone``
  (``loading.py``); ``Backbone``, ``BackboneDims``, ``BackboneError`` (``base.py``);
  ``FAMILIES`` (``families.py``, which also documents which tensor is ``T`` per family).
* ``save_tiny_backbone(directory, family)`` (``tiny.py``): tiny random checkpoints for tests.
* ``checkpoints/lcla-tiny``, the shipped default (docs/lcla_tiny.md), which ``load_backbone("lcla-tiny")``
  finds by name.

The two packages beside this one use the interface and are not part of it: ``models.embeddings`` (the
embedding cache ``lcla-train`` reads) and ``models.pretraining`` (how ``lcla-tiny`` was made: its corpus of
simulator frames, ``lcla-pretrain-backbone``, ``lcla-backbone-probe``). Nothing here imports the simulator.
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
