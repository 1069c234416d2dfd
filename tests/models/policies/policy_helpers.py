"""Tiny widths and helpers shared by the policy tests (a plain module: test files import it by this unique
name, never ``from conftest import``, which finds whichever conftest pytest loaded last)."""

from __future__ import annotations

from pathlib import Path

from tiny_checkpoints import POLICY_TYPES, TINY, TINY_LCLAA  # one set of tiny widths for every test

__all__ = ["FAMILIES", "POLICY_TYPES", "TINY", "TINY_LCLAA", "tiny_policy_config", "tiny_policy_flags"]

FAMILIES = ("siglip", "siglip2", "clip")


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
        flags.append(
            f"--policy.{key}=[{','.join(map(str, value))}]" if isinstance(value, list) else f"--policy.{key}={value}"
        )
    return flags


def train_args(policy_type: str, backbone_dir, dataset, out, *extra) -> list[str]:
    """``lcla-train`` flags of a short tiny run on ``dataset`` (no cache, logs every step), then ``extra``."""
    return [
        f"--policy.type={policy_type}",
        f"--policy.backbone={backbone_dir}",
        *tiny_policy_flags(policy_type),
        f"--dataset.root={dataset}",
        f"--output_dir={out}",
        "--batch_size=16",
        "--num_workers=0",
        "--log_every=1",
        "--progress=false",
        "--cache=false",
        "--policy.optimizer_lr=1e-3",
        *extra,
    ]
