"""Fields every lcla policy shares: the frozen backbone and expert it runs on, its camera views, the
alignment-loss weights and the optimizer presets. Not registered itself: ``lclaa``, ``pela`` and
``lcbc`` subclass it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.optim import AdamWConfig
from lerobot.optim.schedulers import CosineAnnealingWithWarmupSchedulerConfig

from lcla_data import schema
from models.policy_types import DEFAULT_BACKBONE

from .loss import LAMBDA_ACTION, LAMBDA_CONTRAST


def default_train_views() -> list[str]:
    return [schema.image_key(), *(schema.augmented_key(v) for v in range(schema.NUM_AUGMENTED_VIEWS))]


@dataclass
class LCLACommonConfig(PreTrainedConfig):
    """Shared by the three lcla policies.

    The fields a user most likely changes: ``backbone`` (an id or local directory of a frozen VLM),
    ``latent_dim`` (the expert tap, 128/256/512; paper default 256), ``expert_path``.

    Args:
        backbone: Id or local path of the frozen vision-language backbone (``models.backbones``).
        expert_path: Directory of the frozen expert checkpoint, or a shipped expert's name (``v5``, or ``v1`` =
            ``room_a``, which acts in ``recorders.sim.config.V0_WORLD``); ``None`` is the shipped default expert
            (``recorders.expert.DEFAULT_CHECKPOINT``, the newest).
        latent_dim: d_z, the expert latent tap the policy predicts (must be one of the expert's taps).
        camera: The image key read at deployment (``select_action``).
        train_views: Image keys folded into the training batch as independent samples with the same
            target (paper: the frame plus four augmented views); missing keys are skipped.
        backbone_hash / expert_hash: Recorded when the policy is first built; a checkpoint loaded
            against a backbone or expert with other weights is refused. Leave empty.
        lambda_contrast / lambda_action: lambda1 and lambda2 of the alignment loss (paper: 0.8 and 1).
        contrastive_temperature: The InfoNCE temperature, fixed during training (paper: "fixed").
    """

    backbone: str = DEFAULT_BACKBONE
    expert_path: str | None = None
    latent_dim: int = schema.DEFAULT_LATENT_DIM
    camera: str = schema.image_key()
    train_views: list[str] = field(default_factory=default_train_views)
    backbone_hash: str = ""
    expert_hash: str = ""

    lambda_contrast: float = LAMBDA_CONTRAST
    lambda_action: float = LAMBDA_ACTION
    contrastive_temperature: float = 0.1

    # Images go to the backbone's own image processor; latents and actions are used as recorded.
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.IDENTITY,
            "ENV": NormalizationMode.IDENTITY,
            "ACTION": NormalizationMode.IDENTITY,
        }
    )

    optimizer_lr: float = 3e-4
    optimizer_weight_decay: float = 1e-4
    optimizer_grad_clip_norm: float = 1.0
    scheduler_warmup_steps: int = 100

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.latent_dim not in schema.LATENT_DIMS:
            raise ValueError(f"policy.latent_dim: expected one of {schema.LATENT_DIMS}, found {self.latent_dim!r}")
        if not 0.0 <= self.lambda_contrast <= 1.0:
            raise ValueError(f"policy.lambda_contrast: expected a value in [0, 1], found {self.lambda_contrast}")
        if self.contrastive_temperature <= 0:
            raise ValueError(f"policy.contrastive_temperature: expected > 0, found {self.contrastive_temperature}")

    @property
    def latent_key(self) -> str:
        return schema.latent_key(self.latent_dim)

    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(
            lr=self.optimizer_lr, weight_decay=self.optimizer_weight_decay, grad_clip_norm=self.optimizer_grad_clip_norm
        )

    def get_scheduler_preset(self) -> CosineAnnealingWithWarmupSchedulerConfig:
        return CosineAnnealingWithWarmupSchedulerConfig(num_warmup_steps=self.scheduler_warmup_steps)

    def validate_features(self) -> None:
        if self.input_features and self.camera not in self.input_features:
            raise ValueError(
                f"policy.camera: {self.camera!r} is not an input feature; found {sorted(self.input_features)}"
            )

    @property
    def observation_delta_indices(self) -> None:
        return None

    @property
    def action_delta_indices(self) -> None:
        return None

    @property
    def reward_delta_indices(self) -> None:
        return None
