"""The processor pipelines every lcla policy uses: lerobot's default scaffold (rename, batch, device,
normalise; unnormalise, to CPU) with identity normalisation. The task string rides through it in the
transition's complementary data and reaches ``forward``/``select_action`` as ``batch["task"]``; the
backbone's own tokenizer turns it into T inside ``Backbone.encode_text``.
"""

from __future__ import annotations

from typing import Any

import torch
from lerobot.configs import PreTrainedConfig
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

# (pre-processor, post-processor), as every lerobot ``make_<type>_pre_post_processors`` returns them.
Processors = tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]], PolicyProcessorPipeline[PolicyAction, PolicyAction]
]


def make_lcla_pre_post_processors(
    config: PreTrainedConfig, dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None
) -> Processors:
    return make_default_pre_post_processors(config, dataset_stats, normalizer_device=config.device)
