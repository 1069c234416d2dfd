"""What the three lcla policies share: frozen parts kept out of the state_dict, view folding, deployment.

A subclass builds its adapter from the backbone's dims (``build_adapter``), maps backbone features to
outputs (``predict``: ``z_hat`` for LCLAA/PELA, ``action_logits`` for LCBC; LCLAA and LCBC also give
``alpha``) and scores them (``compute_loss``). Everything else lives here.

The backbone and the expert head are attributes the ``nn.Module`` machinery does not see: they are not
in ``state_dict`` (so ``save_pretrained`` writes adapter weights only), not in ``parameters()`` (so
no optimizer or DDP wrapper touches them), yet ``.to(device)`` moves them (``_apply``).
"""

from __future__ import annotations

import logging
from typing import Any

import torch
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import OBS_LANGUAGE_ATTENTION_MASK, OBS_LANGUAGE_TOKENS
from torch import nn

from lcla_data import schema

from .configuration_common import LCLACommonConfig
from .frozen import (
    ExpertHead,
    PolicyCheckpointError,
    check_identity,
    load_frozen_backbone,
    load_frozen_expert,
)
from .views import TEXT_KEY, TEXT_POOLED_KEY, fold_views, patches_key, pooled_key, present_views, task_list

logger = logging.getLogger(__name__)


def mlp(widths: list[int], dropout: float = 0.0) -> nn.Sequential:
    """Linear layers through ``widths`` with GELU (and dropout) between them, none after the last."""
    layers: list[nn.Module] = []
    for i in range(len(widths) - 1):
        layers.append(nn.Linear(widths[i], widths[i + 1]))
        if i < len(widths) - 2:
            layers += [nn.GELU(), nn.Dropout(dropout)] if dropout else [nn.GELU()]
    return nn.Sequential(*layers)


class LCLACommonPolicy(PreTrainedPolicy):
    config_class = LCLACommonConfig
    name = "lcla_common"
    uses_expert = True  # LCBC predicts actions itself and never loads the expert
    reads_pooled_image = True  # predict reads features["image_pooled"] (PELA); lcla-eval skips the MAP head if not

    def __init__(
        self,
        config: LCLACommonConfig,
        dataset_stats: dict | None = None,
        dataset_meta: Any | None = None,
        backbone: nn.Module | None = None,
        expert: ExpertHead | None = None,
        **kwargs: Any,
    ):
        super().__init__(config)
        config.validate_features()
        backbone = backbone if backbone is not None else load_frozen_backbone(config.backbone)
        backbone_hash = backbone.weights_hash()
        check_identity("backbone_hash", config.backbone_hash, backbone_hash, f"backbone {config.backbone!r}")
        config.backbone_hash = backbone_hash
        if self.uses_expert:
            expert = expert if expert is not None else load_frozen_expert(config.expert_path, config.latent_dim)
            if expert.latent_dim != config.latent_dim:
                raise PolicyCheckpointError(
                    f"policy.latent_dim: {config.latent_dim}, but the expert head given is tap {expert.latent_dim}"
                )
            expert_hash = expert.weights_hash()
            check_identity("expert_hash", config.expert_hash, expert_hash, f"expert {expert.source!r}")
            config.expert_hash = expert_hash
        else:
            expert = None
        # Plain attributes, not submodules: see the module docstring.
        object.__setattr__(self, "backbone", backbone)
        object.__setattr__(self, "expert", expert)
        self._text_memo: dict[Any, tuple[torch.Tensor, torch.Tensor]] = {}  # prompt or token row -> (T, pooled)
        self.last_alpha: torch.Tensor | None = None
        self.build_adapter(backbone.dims)
        logger.info(
            "%s: %d adapter parameters over frozen backbone %s%s",
            self.name,
            self.num_adapter_parameters(),
            config.backbone,
            "" if expert is None else f" and expert {expert.source} (d_z={expert.latent_dim})",
        )

    # ------------------------------------------------------------------ subclass interface
    def build_adapter(self, dims: Any) -> None:
        raise NotImplementedError

    def predict(self, features: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        raise NotImplementedError

    def compute_loss(
        self, outputs: dict[str, torch.Tensor], targets: dict[str, torch.Tensor], sample_ids: torch.Tensor
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        raise NotImplementedError

    def target_keys(self) -> list[str]:
        raise NotImplementedError

    def with_targets(self, batch: dict[str, Any]) -> dict[str, Any]:
        """``batch`` with every target key; a missing expert latent is computed from the privileged state."""
        missing = [k for k in self.target_keys() if k not in batch]
        if not missing:
            return batch
        if self.expert is not None and missing == [self.config.latent_key] and schema.STATE in batch:
            return {**batch, self.config.latent_key: self.expert.encode(batch[schema.STATE])}
        raise KeyError(
            f"batch: missing target feature(s) {missing}"
            + (f" and {schema.STATE!r} to compute it from" if self.expert is not None else "")
            + f"; found {sorted(batch)}"
        )

    def action_from_outputs(self, outputs: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.expert.act(outputs["z_hat"])

    # ------------------------------------------------------------------ frozen parts
    def _apply(self, fn, recurse: bool = True):  # noqa: ANN001 (torch's signature)
        super()._apply(fn, recurse)
        if "backbone" in self.__dict__:
            self.backbone._apply(fn, recurse)
            if self.expert is not None:
                self.expert._apply(fn, recurse)
            self._text_memo.clear()
        return self

    def num_adapter_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    @classmethod
    def _load_as_safetensor(cls, model, model_file: str, map_location: str, strict: bool):  # noqa: ANN001, ANN206
        """lerobot's loader (strict), after a one-line refusal of weights that do not fit the config."""
        from safetensors import safe_open

        with safe_open(model_file, "pt") as f:
            found = {k: tuple(f.get_slice(k).get_shape()) for k in f.keys()}  # noqa: SIM118 (no items())
        expected = {k: tuple(v.shape) for k, v in model.state_dict().items()}
        if found != expected:
            raise PolicyCheckpointError(model.describe_mismatch(model_file, found, expected))
        return super()._load_as_safetensor(model, model_file, map_location, True)

    def describe_mismatch(self, model_file: str, found: dict, expected: dict) -> str:
        c = self.config
        for key in expected.keys() & found.keys():
            if found[key] != expected[key] and expected[key][0] == c.latent_dim and found[key][0] in schema.LATENT_DIMS:
                return (
                    f"policy.latent_dim: the checkpoint {model_file} predicts latents of width {found[key][0]}, "
                    f"not {c.latent_dim}; load it with its own latent_dim or train one for d_z={c.latent_dim}"
                )
        differing = sorted(k for k in expected.keys() | found.keys() if found.get(k) != expected.get(k))
        key = differing[0]
        return (
            f"{model_file}: tensor {key!r} has shape {found.get(key)}, the {c.type} config expects "
            f"{expected.get(key)} ({len(differing)} tensor(s) differ); config.json and weights disagree"
        )

    # ------------------------------------------------------------------ features
    def encode_text(self, tasks: list[str]) -> tuple[torch.Tensor, torch.Tensor]:
        """(T, pooled text) for each task; the small prompt set is encoded once per distinct string."""
        new = sorted({t for t in tasks if t not in self._text_memo})
        if new:
            with torch.no_grad():
                text, pooled = self.backbone.encode_text(new)
            for i, t in enumerate(new):
                self._text_memo[t] = (text[i], pooled[i])
        text = torch.stack([self._text_memo[t][0] for t in tasks])
        pooled = torch.stack([self._text_memo[t][1] for t in tasks])
        return text, pooled

    def encode_tokens(
        self, input_ids: torch.Tensor, attention_mask: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(T, pooled text) from the tokens lerobot's ``TokenizerProcessorStep`` wrote; each distinct token
        row (one per prompt of the small prompt set) is encoded once."""
        mask = torch.ones_like(input_ids) if attention_mask is None else attention_mask
        keys = [(tuple(ids.tolist()), tuple(m.tolist())) for ids, m in zip(input_ids, mask, strict=True)]
        new = sorted({k for k in keys if k not in self._text_memo})
        if new:
            ids = torch.tensor([k[0] for k in new], dtype=torch.long)
            masks = torch.tensor([k[1] for k in new], dtype=torch.long)
            text, pooled = self.backbone.encode_tokens(ids, masks)
            for i, k in enumerate(new):
                self._text_memo[k] = (text[i], pooled[i])
        return (torch.stack([self._text_memo[k][0] for k in keys]), torch.stack([self._text_memo[k][1] for k in keys]))

    def batch_features(self, batch: dict[str, Any], image_key: str) -> dict[str, torch.Tensor]:
        """Features of one view of ``batch``: its cached features where the batch carries them (see
        ``views``), else the backbone's on its images; the same for the task's text."""
        if patches_key(image_key) in batch:
            patches, image_pooled = batch[patches_key(image_key)], batch[pooled_key(image_key)]
        else:
            images = batch[image_key]
            with torch.no_grad():
                patches, image_pooled = self.backbone.encode_images(images.unsqueeze(0) if images.ndim == 3 else images)
        if TEXT_KEY in batch:
            text, text_pooled = batch[TEXT_KEY], batch[TEXT_POOLED_KEY]
        elif OBS_LANGUAGE_TOKENS in batch:  # the pipeline's TokenizerProcessorStep tokenized the task
            text, text_pooled = self.encode_tokens(batch[OBS_LANGUAGE_TOKENS], batch.get(OBS_LANGUAGE_ATTENTION_MASK))
        else:
            text, text_pooled = self.encode_text(task_list(batch, patches.shape[0]))
        return {"patches": patches, "image_pooled": image_pooled, "text": text, "text_pooled": text_pooled}

    # ------------------------------------------------------------------ lerobot's interface
    def get_optim_params(self) -> list[nn.Parameter]:
        return [p for p in self.parameters() if p.requires_grad]

    def reset(self) -> None:
        self.last_alpha = None

    def forward(self, batch: dict[str, Any], reduction: str = "mean") -> tuple[torch.Tensor, dict[str, float]]:
        """Loss over every view in ``config.train_views`` present in ``batch``, each an independent sample."""
        if reduction != "mean":
            raise ValueError(f"reduction: only 'mean' is supported, found {reduction!r}")
        batch = self.with_targets(batch)
        views = present_views(batch, self.config.train_views) or [self.config.camera]
        targets = {k: batch[k] for k in self.target_keys()}
        features, targets, sample_ids = fold_views([self.batch_features(batch, k) for k in views], targets)
        loss, terms = self.compute_loss(self.predict(features), targets, sample_ids)
        logs = {name: float(value.detach()) for name, value in terms.items()}
        logs["views"] = float(len(views))
        return loss, logs

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Any], **kwargs: Any) -> torch.Tensor:
        """(B, 1, 2): one action per observation (the policies are reactive, no chunking)."""
        outputs = self.predict(self.batch_features(batch, self.config.camera))
        self.last_alpha = outputs.get("alpha")
        return self.action_from_outputs(outputs).unsqueeze(1)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Any], **kwargs: Any) -> torch.Tensor:
        """(B, 2) wheel commands in [-1, 1] from ``batch[config.camera]`` and ``batch['task']``."""
        return self.predict_action_chunk(batch)[:, 0]
