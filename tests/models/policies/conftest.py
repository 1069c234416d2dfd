"""Fixtures of the policy tests: tiny real backbone checkpoints, tiny adapter configs and one tiny recorded,
augmented dataset with the shipped expert's real latents (64x64 frames, 4 episodes of 20 steps)."""

from __future__ import annotations

from pathlib import Path

import pytest
from policy_helpers import FAMILIES


@pytest.fixture(scope="session")
def backbone_dirs(build_once) -> dict[str, Path]:
    from models.backbones import save_tiny_backbone

    def build(root: Path) -> None:
        for family in FAMILIES:
            save_tiny_backbone(root / family, family)

    root = build_once("policy-backbones", build)
    return {family: root / family for family in FAMILIES}


@pytest.fixture(scope="session")
def backbone_dir(backbone_dirs) -> Path:
    return backbone_dirs["siglip"]


@pytest.fixture(scope="session")
def policy_dataset(build_once, record_tiny) -> Path:
    """An augmented recording (ego + ego_aug0..3) of the shipped default expert: 4 episodes, 80 frames."""
    from lcla_data.augment import AugmentConfig, augment_dataset

    def build(root: Path) -> None:
        src = record_tiny(root / "rec", random_expert_seed=None, num_frames=80)
        augment_dataset(AugmentConfig(src=src, dst=root / "rec_aug", progress=False))

    return build_once("policy-data", build) / "rec_aug"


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
