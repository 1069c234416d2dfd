"""Fixtures of the policy tests: tiny real backbone checkpoints, tiny adapter configs and one tiny recorded,
augmented dataset with the shipped expert's real latents (64x64 frames, 4 episodes of 20 steps)."""

from __future__ import annotations

from pathlib import Path

import pytest

FAMILIES = ("siglip", "siglip2", "clip")
# Adapter widths small enough for 2 busy CPU cores; the defaults are the paper's (benchmarks use them).
TINY_LCLAA = {"hidden_dim": 32, "num_heads": 2, "num_queries": 2, "num_blocks": 1, "score_hidden_dim": 32}
TINY = {"lclaa": TINY_LCLAA, "lcbc": {**TINY_LCLAA, "encoder_dim": 32, "head_hidden_dim": 16},
        "pela": {"hidden_dims": [64, 64]}}
POLICY_TYPES = ("lclaa", "pela", "lcbc")


def tiny_policy_config(policy_type: str, backbone: Path | str, **overrides):
    """A registered lcla config with tiny widths, on CPU."""
    from lerobot.configs import PreTrainedConfig

    import models.policies  # noqa: F401  (registers the types)

    cls = PreTrainedConfig.get_choice_class(policy_type)
    return cls(backbone=str(backbone), device="cpu", **{**TINY[policy_type], **overrides})


def tiny_policy_flags(policy_type: str) -> list[str]:
    """The same tiny widths as ``--policy.*`` flags for lerobot-train / lcla-train."""
    flags = []
    for key, value in TINY[policy_type].items():
        flags.append(f"--policy.{key}=[{','.join(map(str, value))}]" if isinstance(value, list)
                     else f"--policy.{key}={value}")
    return flags


@pytest.fixture(scope="session")
def backbone_dirs(tmp_path_factory) -> dict[str, Path]:
    from models.backbones import save_tiny_backbone

    root = tmp_path_factory.mktemp("policy-backbones")
    return {family: save_tiny_backbone(root / family, family) for family in FAMILIES}


@pytest.fixture(scope="session")
def backbone_dir(backbone_dirs) -> Path:
    return backbone_dirs["siglip"]


@pytest.fixture(scope="session")
def policy_dataset(tmp_path_factory, record_tiny) -> Path:
    """An augmented recording (ego + ego_aug0..3) of the shipped Room A expert: 4 episodes, 80 frames."""
    from lcla_data.augment import AugmentConfig, augment_dataset

    root = tmp_path_factory.mktemp("policy-data")
    src = record_tiny(root / "rec", random_expert_seed=None, num_frames=80)
    return augment_dataset(AugmentConfig(src=src, dst=root / "rec_aug", progress=False))


@pytest.fixture(scope="session")
def frame_batch(policy_dataset) -> dict:
    """Six frames of ``policy_dataset`` as a lerobot-train batch (every camera, latents, task strings)."""
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/policy", root=policy_dataset)
    items = [ds[i] for i in (0, 5, 21, 30, 45, 70)]
    batch = {k: torch.stack([it[k] for it in items]) for k, v in items[0].items() if isinstance(v, torch.Tensor)}
    batch["task"] = [it["task"] for it in items]
    return batch
