"""Fixtures of the evaluation tests: a tiny real backbone checkpoint and one untrained tiny policy checkpoint per
type (``save_pretrained`` over it), plus short-episode env settings (64x64 images)."""

from __future__ import annotations

from pathlib import Path

import pytest

# Adapter widths small enough for 2 busy CPU cores (as tests/policies/conftest.py).
TINY_LCLAA = {"hidden_dim": 32, "num_heads": 2, "num_queries": 2, "num_blocks": 1, "score_hidden_dim": 32}
TINY = {"lclaa": TINY_LCLAA, "lcbc": {**TINY_LCLAA, "encoder_dim": 32, "head_hidden_dim": 16},
        "pela": {"hidden_dims": [64, 64]}}
POLICY_TYPES = ("lclaa", "pela", "lcbc")


def short_env(steps: int = 30, **overrides):
    """Evaluation env settings: 64x64 camera, episodes capped at ``steps`` control steps."""
    from lcla_data import schema
    from recorders.sim import EnvConfig

    return EnvConfig(domain_randomization=False, image_size=(64, 64), episode_seconds=steps / schema.FPS, **overrides)


@pytest.fixture(scope="session")
def eval_backbone(tmp_path_factory) -> Path:
    from models.backbones import save_tiny_backbone

    return save_tiny_backbone(tmp_path_factory.mktemp("eval-backbone") / "siglip", "siglip")


@pytest.fixture(scope="session")
def policy_checkpoints(tmp_path_factory, eval_backbone) -> dict[str, Path]:
    """``{type: pretrained_model dir}``: untrained tiny policies over the tiny backbone (what lcla-train saves)."""
    import torch
    from lerobot.configs import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class

    import models.policies  # noqa: F401  (registers the types)

    root = tmp_path_factory.mktemp("eval-policies")
    out = {}
    for policy_type in POLICY_TYPES:
        torch.manual_seed(0)
        config = PreTrainedConfig.get_choice_class(policy_type)(backbone=str(eval_backbone), device="cpu",
                                                                **TINY[policy_type])
        policy = get_policy_class(policy_type)(config)
        out[policy_type] = root / policy_type / "pretrained_model"
        policy.save_pretrained(out[policy_type])
    return out
