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
