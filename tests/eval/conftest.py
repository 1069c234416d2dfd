"""Fixtures of the evaluation tests: a tiny real backbone checkpoint and one untrained tiny policy checkpoint per
type (``save_pretrained`` over it), plus short-episode env settings (64x64 images)."""

from __future__ import annotations

from pathlib import Path

import pytest
from eval_helpers import POLICY_TYPES, TINY


@pytest.fixture(scope="session")
def eval_backbone(build_once) -> Path:
    from models.backbones import save_tiny_backbone

    return build_once("eval-backbone", lambda root: save_tiny_backbone(root / "siglip", "siglip")) / "siglip"


@pytest.fixture(scope="session")
def policy_checkpoints(build_once, eval_backbone) -> dict[str, Path]:
    """``{type: pretrained_model dir}``: untrained tiny policies over the tiny backbone (what lcla-train saves)."""
    import torch
    from lerobot.configs import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    import models.policies  # noqa: F401  (registers the types, in every worker)

    def build(root: Path) -> None:
        for policy_type in POLICY_TYPES:
            torch.manual_seed(0)
            config = PreTrainedConfig.get_choice_class(policy_type)(backbone=str(eval_backbone), device="cpu",
                                                                    **TINY[policy_type])
            policy = get_policy_class(policy_type)(config)
            policy.save_pretrained(root / policy_type / "pretrained_model")
            for processor in make_pre_post_processors(config):  # as lcla-train saves them (lerobot-eval loads them)
                processor.save_pretrained(root / policy_type / "pretrained_model")

    root = build_once("eval-policies", build)
    return {policy_type: root / policy_type / "pretrained_model" for policy_type in POLICY_TYPES}
