"""What every card generator shares: the templates, the licence, the expert hash and small tables."""

from __future__ import annotations

import shlex
from importlib import resources
from typing import Any

LICENSE = "apache-2.0"  # the project's licence (pyproject.toml), for code, weights and recordings alike
PAPER = "Language-Conditioned Latent Alignment for vision-language navigation (LCLA)"
HOMEPAGE = "https://github.com/lcla/lcla"
CARD_NAME = "README.md"


def template(name: str) -> str:
    """The Jinja template ``hub_cards/templates/<name>``."""
    return (resources.files("hub_cards") / "templates" / name).read_text()


def expert_hash(source: str | None, random_seed: int | None = None) -> str:
    """sha256 of the expert actor's tensors (the ``expert_hash`` a policy checkpoint records), for a recording
    made before datasets stored it: loads the expert named in the recording's settings."""
    from types import SimpleNamespace

    from recorders.rollout import load_expert_for  # lazy: mujoco

    return load_expert_for(SimpleNamespace(random_expert_seed=random_seed, expert=source)).weights_hash()


def table(header: list[str], rows: list[list[Any]]) -> str:
    """A Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def fmt(value: Any, digits: int = 3) -> str:
    """A number for a card: floats to ``digits`` decimals, everything else as is."""
    return f"{value:.{digits}f}" if isinstance(value, float) else str(value)


def flags(values: dict[str, Any], prefix: str = "") -> list[str]:
    """``{"a": 1, "env": {"room": "x"}}`` as draccus flags ``--a 1 --env.room x`` (lists as ``[1,2]``)."""
    out: list[str] = []
    for key, value in values.items():
        if isinstance(value, dict):
            out += flags(value, f"{prefix}{key}.")
        elif value is None:
            continue
        else:
            text = (
                "[" + ",".join(str(v) for v in value) + "]"
                if isinstance(value, list | tuple)
                else str(value).lower()
                if isinstance(value, bool)
                else str(value)
            )
            out += [f"--{prefix}{key}", shlex.quote(text)]
    return out
