"""``lcla-card``: write (and optionally push) the card of a dataset, expert, backbone or policy.

    lcla-card dataset --root outputs/datasets/room_a_demo
    lcla-card expert                                  # the shipped default expert (--path room_a: v1)
    lcla-card backbone --path models/backbones/checkpoints/lcla-tiny
    lcla-card policy --path outputs/train/lclaa --eval_json outputs/eval/main/results.json

The first word picks the kind; each kind has its own config (``lcla-card <kind> --help``). The card
goes to ``README.md`` in the artefact's directory unless ``--output`` says otherwise."""

from __future__ import annotations

import logging
import sys
from dataclasses import dataclass
from pathlib import Path

from lcla_data.cli import check_choices, run_cli
from lcla_data.hub import check_can_push, push_folder
from recorders.expert import checkpoint_dir

from .dataset import dataset_card
from .expert import expert_card
from .models import backbone_card, policy_card, pretrained_dir

logger = logging.getLogger(__name__)


@dataclass
class HubConfig:
    """Where the card goes besides the file."""

    push_to_hub: bool = False  # also upload the card to the Hub (needs a token; fails at once when offline)
    hub_repo_id: str | None = None  # the Hub repo to push to, <user>/<name>


@dataclass
class DatasetCardConfig(HubConfig):
    """``lcla-card dataset`` settings. Most often changed: ``root``."""

    root: Path = Path("outputs/datasets/room_a_expert")  # the lcla dataset (lcla-record or lcla-augment output)
    repo_id: str | None = None  # the repo id named on the card (None: the one stored in meta)
    output: Path | None = None  # where the card goes (None: <root>/README.md)


@dataclass
class ExpertCardConfig(HubConfig):
    """``lcla-card expert`` settings."""

    path: Path | None = None  # expert directory or shipped name: v5, room_a (v1) (None: the newest shipped)
    output: Path | None = None  # where the card goes (None: <path>/README.md)


@dataclass
class BackboneCardConfig(HubConfig):
    """``lcla-card backbone`` settings."""

    path: Path = Path("models/backbones/checkpoints/lcla-tiny")  # a save_pretrained backbone directory
    output: Path | None = None  # where the card goes (None: <path>/README.md)


@dataclass
class PolicyCardConfig(HubConfig):
    """``lcla-card policy`` settings. Most often changed: ``path``, ``eval_json``."""

    path: Path = Path("outputs/train/lclaa")  # lcla-train output dir or a pretrained_model directory
    eval_json: Path | None = None  # lcla-eval results.json whose rows become the card's model-index
    output: Path | None = None  # where the card goes (None: <pretrained_model>/README.md)


CONFIGS = {
    "dataset": DatasetCardConfig,
    "expert": ExpertCardConfig,
    "backbone": BackboneCardConfig,
    "policy": PolicyCardConfig,
}
CLI_REFERENCE_ARGS = [[kind] for kind in CONFIGS]  # docs/cli.md renders each kind's --help


def card_for(cfg: HubConfig):
    """(the ``huggingface_hub`` card, its default directory, the Hub repo type) for a card config."""
    if isinstance(cfg, DatasetCardConfig):
        return dataset_card(cfg.root, cfg.repo_id), Path(cfg.root), "dataset"
    if isinstance(cfg, ExpertCardConfig):
        path = checkpoint_dir(cfg.path)
        return expert_card(path), path, "model"
    if isinstance(cfg, BackboneCardConfig):
        return backbone_card(cfg.path), Path(cfg.path), "model"

    return policy_card(cfg.path, cfg.eval_json), pretrained_dir(cfg.path), "model"


def write_card(cfg: HubConfig) -> Path:
    """Write the card ``cfg`` asks for (checking a push is possible first); returns its path."""

    check_choices(cfg)
    if cfg.push_to_hub:
        check_can_push(cfg.hub_repo_id)
    card, directory, repo_type = card_for(cfg)
    out = Path(cfg.output) if getattr(cfg, "output", None) is not None else directory / "README.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    card.save(out)
    logger.info("wrote %s", out)
    if cfg.push_to_hub:
        push_folder(out.parent, cfg.hub_repo_id, repo_type, "lcla-card", allow_patterns=[out.name])
    return out


def main(argv: list[str] | None = None) -> None:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] not in CONFIGS:
        found = args[0] if args else "nothing"
        if found in ("-h", "--help"):
            sys.stdout.write(f"usage: lcla-card {{{','.join(CONFIGS)}}} [--help] [flags]\n\n{__doc__}")
            raise SystemExit(0)
        raise SystemExit(f"lcla-card: error: expected a kind, one of {list(CONFIGS)}, first; found {found!r}")
    run_cli(f"card {args[0]}", CONFIGS[args[0]], write_card, args[1:])


if __name__ == "__main__":
    main()
