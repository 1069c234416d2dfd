"""The resumable pretraining checkpoint: model and AdamW state as safetensors, step, RNG and schedule as JSON (never
pickle), written aside and then renamed (``models.run_log.write_checkpoint``) so it is complete or absent."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from models.run_log import write_checkpoint


def save_checkpoint(directory: Path, model: Any, optimizer: Any, state: dict[str, Any]) -> None:
    from safetensors.torch import save_file

    tensors, scalars = {}, {}
    for pid, entry in optimizer.state_dict()["state"].items():
        for key, value in entry.items():
            if hasattr(value, "shape") and value.ndim > 0:
                tensors[f"{pid}.{key}"] = value.contiguous()
            else:
                scalars[f"{pid}.{key}"] = float(value)
    with write_checkpoint(directory) as tmp:  # complete or absent: written aside, then renamed
        save_file({k: v.contiguous() for k, v in model.state_dict().items()}, tmp / "model.safetensors")
        save_file(tensors, tmp / "optimizer.safetensors")
        (tmp / "state.json").write_text(json.dumps({**state, "optimizer_scalars": scalars}))


def load_checkpoint(directory: Path, model: Any, optimizer: Any) -> dict[str, Any]:
    import torch
    from safetensors.torch import load_file

    model.load_state_dict(load_file(directory / "model.safetensors"))
    state = json.loads((directory / "state.json").read_text())
    tensors = load_file(directory / "optimizer.safetensors")
    saved = optimizer.state_dict()
    entries: dict[int, dict[str, Any]] = {}
    for key, value in tensors.items():
        pid, name = key.split(".", 1)
        entries.setdefault(int(pid), {})[name] = value
    for key, value in state.pop("optimizer_scalars").items():
        pid, name = key.split(".", 1)
        entries.setdefault(int(pid), {})[name] = torch.tensor(value)
    saved["state"] = entries
    optimizer.load_state_dict(saved)
    return state
