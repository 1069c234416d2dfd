"""lcla's policy types and their default backbone, without torch or lerobot: ``--help``, the config checks and the
card writers read them here, and ``models.policies`` registers one LeRobot config per type (``lclaa``, ``pela``,
``lcbc``)."""

from __future__ import annotations

from typing import Literal, get_args

PolicyType = Literal["lclaa", "pela", "lcbc"]  # a named alias: draccus reads no help beside a quoted annotation
POLICY_TYPES: tuple[PolicyType, ...] = get_args(PolicyType)  # in the paper's order of presentation
DEFAULT_BACKBONE = (
    "lcla-tiny"  # every policy's default backbone: the embedded one pretrained on procedural rooms (DESIGN.md)
)

__all__ = ["DEFAULT_BACKBONE", "POLICY_TYPES", "PolicyType"]
