"""Tiny artefacts the evaluation, card and bad-input tests share (a plain module, imported by this unique name;
``tests/conftest.py`` builds them once per session): untrained lcla policy checkpoints over a tiny real backbone,
and an untrained stock LeRobot ACT checkpoint, each as its trainer saves it (weights, config, processors)."""

from __future__ import annotations

from pathlib import Path

from models.policy_types import POLICY_TYPES

# Adapter widths small enough for 2 busy CPU cores; the defaults are the paper's (benchmarks use them).
TINY_LCLAA = {"hidden_dim": 32, "num_heads": 2, "num_queries": 2, "num_blocks": 1, "score_hidden_dim": 32}
TINY = {
    "lclaa": TINY_LCLAA,
    "lcbc": {**TINY_LCLAA, "encoder_dim": 32, "head_hidden_dim": 16},
    "pela": {"hidden_dims": [64, 64]},
}
STOCK_ACT_IMAGE_SIZE = (64, 64)


def save_tiny_policies(root: Path, backbone: Path) -> dict[str, Path]:
    """``{type: pretrained_model dir}``: untrained tiny policies over ``backbone`` (what lcla-train saves)."""
    import torch
    from lerobot.configs import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    import models.policies  # noqa: F401  (registers the types)

    out = {}
    for policy_type in POLICY_TYPES:
        torch.manual_seed(0)
        config = PreTrainedConfig.get_choice_class(policy_type)(
            backbone=str(backbone), device="cpu", **TINY[policy_type]
        )
        policy = get_policy_class(policy_type)(config)
        out[policy_type] = root / policy_type / "pretrained_model"
        policy.save_pretrained(out[policy_type])
        for processor in make_pre_post_processors(config):  # as lcla-train saves them (lerobot-eval loads them)
            processor.save_pretrained(out[policy_type])
    return out


def save_tiny_stock_act(directory: Path) -> Path:
    """An untrained stock LeRobot ACT (ego camera at 64x64 and ``observation.state`` in, the two wheel actions out;
    ResNet-18 without downloaded weights) saved as ``lerobot-train`` saves one: policy, config and both processor
    pipelines with unit normalisation stats. In seconds, where ``tests/conftest.py: tiny_act`` trains."""
    import torch
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    from lcla_data import schema

    inputs = {
        schema.image_key(): PolicyFeature(FeatureType.VISUAL, (3, *STOCK_ACT_IMAGE_SIZE)),
        schema.ROBOT_STATE: PolicyFeature(FeatureType.STATE, (len(schema.ROBOT_STATE_NAMES),)),
    }
    outputs = {"action": PolicyFeature(FeatureType.ACTION, (schema.ACTION_DIM,))}
    config = ACTConfig(
        input_features=inputs,
        output_features=outputs,
        chunk_size=10,
        n_action_steps=10,
        dim_model=64,
        dim_feedforward=128,
        n_encoder_layers=1,
        pretrained_backbone_weights=None,
        device="cpu",
    )
    torch.manual_seed(0)
    get_policy_class("act")(config).save_pretrained(directory)
    features = {**inputs, **outputs}
    stats = {key: {"mean": torch.zeros(f.shape), "std": torch.ones(f.shape)} for key, f in features.items()}
    for processor in make_pre_post_processors(config, dataset_stats=stats):
        processor.save_pretrained(directory)
    return directory
