"""Pre/post-processors for PELA (lerobot finds ``make_pela_pre_post_processors`` by naming convention)."""

from __future__ import annotations

import torch

from ..common.processor_common import Processors, make_lcla_pre_post_processors
from .configuration_pela import PELAConfig


def make_pela_pre_post_processors(
    config: PELAConfig, dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None
) -> Processors:
    return make_lcla_pre_post_processors(config, dataset_stats)
