"""The processor pipelines every lcla policy uses: lerobot's default scaffold (rename, batch, device,
normalise; unnormalise, to CPU) with identity normalisation, plus lerobot's own ``TokenizerProcessorStep``
loaded by path from the policy's backbone snapshot (as ``BackboneTokenizerStep``, which also lower-cases the
prompt for a checkpoint trained on lower-cased text: SigLIP2). The step reads the frame's ``task`` (the prompt)
and writes ``observation.language.tokens`` / ``.attention_mask``; the policy encodes those tokens with the
frozen text tower (``Backbone.encode_tokens``). The settings (``max_length``, padding and its side, lower-casing)
are the backbone's own (``models.backbones.families.TextPreprocessing``), so the tokens equal what
``Backbone.encode_text`` makes from the same string.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from lerobot.configs import PreTrainedConfig
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, TokenizerProcessorStep
from lerobot.processor.factory import make_default_policy_processor_steps, make_policy_processor_pipelines

from models.backbones import tokenizer_step_settings

# (pre-processor, post-processor), as every lerobot ``make_<type>_pre_post_processors`` returns them.
Processors = tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]], PolicyProcessorPipeline[PolicyAction, PolicyAction]
]


@dataclass
class BackboneTokenizerStep(TokenizerProcessorStep):
    """lerobot's ``TokenizerProcessorStep``, lower-casing the prompts first where ``lowercase`` (SigLIP2's
    training text was lower-cased; its Gemma tokenizer does not do it). Saved by class path, not under lerobot's
    registry name (which would reload it as the plain step)."""

    _registry_name = None  # inherited from the parent's registration otherwise
    lowercase: bool = False  # lower-case each prompt before tokenizing

    def _tokenize_text(self, text: str | list[str]) -> dict[str, torch.Tensor]:
        if self.lowercase:
            text = text.lower() if isinstance(text, str) else [t.lower() for t in text]
        return super()._tokenize_text(text)

    def get_config(self) -> dict[str, Any]:
        return {**super().get_config(), "lowercase": self.lowercase}


def make_lcla_pre_post_processors(
    config: PreTrainedConfig, dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None
) -> Processors:
    s = make_default_policy_processor_steps(config, dataset_stats, normalizer_device=config.device)
    tokenize = BackboneTokenizerStep(**tokenizer_step_settings(config.backbone))
    return make_policy_processor_pipelines(
        input_steps=[s.rename_observations, s.add_batch_dim, tokenize, s.to_device, s.normalize],
        output_steps=[s.unnormalize, s.to_cpu],
    )
