"""The pretraining run's learning rate and its ``--steps`` history: linear warm-up, then a cosine to 0.05 x the peak
over the run's total, re-stretched when a resume asks for more steps (a warm restart)."""

from __future__ import annotations

import math
from typing import Any


def learning_rate(step: int, lr: float, warmup_steps: int, steps: int) -> float:
    """The rate at ``step``: ``lr`` x (step + 1) / ``warmup_steps`` during the warm-up, then the cosine from ``lr``
    to 0.05 x ``lr`` at ``steps``."""
    if step < warmup_steps:
        return lr * (step + 1) / warmup_steps
    progress = (step - warmup_steps) / max(1, steps - warmup_steps)
    return lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(1.0, progress))))


def extend_schedule(state: dict[str, Any], steps: int) -> list[dict[str, int]]:
    """The run's ``--steps`` history: one ``{"from_step", "steps"}`` per ``steps`` it ran under, this one appended
    when it differs from the last (a resume with a larger ``--steps`` re-stretches the cosine over the new total: a
    warm restart at ``from_step``). A checkpoint older than the history is taken to have finished its own steps."""
    schedule = [
        dict(s) for s in state.get("schedule") or ([{"from_step": 0, "steps": state["step"]}] if state["step"] else [])
    ]
    if not schedule or schedule[-1]["steps"] != steps:
        schedule.append({"from_step": state["step"], "steps": steps})
    return schedule
