"""Pre/post-processors for LCLAA (lerobot finds ``make_lclaa_pre_post_processors`` by naming convention)."""

from __future__ import annotations

import torch

from ..common.processor_common import Processors, make_lcla_pre_post_processors
from .configuration_lclaa import LCLAAConfig


def make_lclaa_pre_post_processors(
    config: LCLAAConfig, dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None
) -> Processors:
    return make_lcla_pre_post_processors(config, dataset_stats)
