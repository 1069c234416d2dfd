"""Stage 1: the privileged PPO expert with frozen latent taps.

```python
from recorders.expert import FrozenExpert, load_expert, save_expert, DEFAULT_CHECKPOINT, LATENT_TAPS
expert = load_expert()                 # the shipped default expert (DEFAULT_CHECKPOINT, the newest)
v1 = load_expert("room_a")             # a shipped expert by name (or any checkpoint directory)
z = expert.encode(state, 256)          # (N, 256)
a = expert.act_from_latent(z, 256)     # == expert.act(state)
zs = expert.encode_all(state)          # {512: ..., 256: ..., 128: ...}, one forward pass
```

The constants come from ``spec`` (no torch); the torch-backed names load on first use, so console
scripts in this package start without importing torch.
"""

from __future__ import annotations

from typing import Any

from .spec import (
    ACTION_DIM,
    CONFIG_NAME,
    DEFAULT_CHECKPOINT,
    LATENT_TAPS,
    OBS_DIM,
    OBS_LAYOUT,
    WEIGHTS_NAME,
    checkpoint_dir,
    shipped_names,
)

_LAZY = {
    "ExpertActor": "network",
    "FrozenExpert": "network",
    "ExpertCheckpointError": "checkpoint_config",
    "load_expert": "checkpoint",
    "save_expert": "checkpoint",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from importlib import import_module

        return getattr(import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "ACTION_DIM",
    "CONFIG_NAME",
    "DEFAULT_CHECKPOINT",
    "LATENT_TAPS",
    "OBS_DIM",
    "OBS_LAYOUT",
    "WEIGHTS_NAME",
    "ExpertActor",
    "ExpertCheckpointError",
    "FrozenExpert",
    "checkpoint_dir",
    "load_expert",
    "save_expert",
    "shipped_names",
]
