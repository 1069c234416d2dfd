"""Hub cards filled from lcla's artefacts: ``dataset_card``, ``expert_card``, ``backbone_card``,
``policy_card`` (``huggingface_hub`` card objects) and ``write_cards`` for a whole run (the demo's call);
``lcla-card`` is the command (``hub_cards.cli``)."""

from __future__ import annotations

from pathlib import Path

from .dataset import dataset_card
from .expert import expert_card
from .models import backbone_card, policy_card

__all__ = ["backbone_card", "dataset_card", "expert_card", "policy_card", "write_cards"]


def write_cards(
    datasets: list[str | Path] = (),
    policies: list[str | Path] = (),
    eval_json: str | Path | None = None,
    experts: list[str | Path] = (),
    backbones: list[str | Path] = (),
) -> list[Path]:
    """Write ``README.md`` beside every artefact given (policies with their rows of ``eval_json``); returns the
    card paths."""
    from .cli import (  # lazy: __main__ (python -m hub_cards.cli must find it not imported yet)
        BackboneCardConfig,
        DatasetCardConfig,
        ExpertCardConfig,
        PolicyCardConfig,
        write_card,
    )

    configs = [
        *(DatasetCardConfig(root=Path(p)) for p in datasets),
        *(PolicyCardConfig(path=Path(p), eval_json=Path(eval_json) if eval_json else None) for p in policies),
        *(ExpertCardConfig(path=Path(p)) for p in experts),
        *(BackboneCardConfig(path=Path(p)) for p in backbones),
    ]
    return [write_card(cfg) for cfg in configs]
