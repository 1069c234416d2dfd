"""``lcla-train``'s settings (``TrainConfig``: every flag, ``--help``'s source; ``--policy.type`` picks the policy
whose config takes the other ``--policy.*`` flags) and its one error class."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from models.policy_types import PolicyType


@dataclass
class TrainDatasetConfig:
    root: Path = Path("outputs/datasets/room_a_expert_aug")  # an lcla dataset (lcla-record, then lcla-augment)
    val_fraction: float = 0.1  # share of episodes held out for validation (at least one episode)
    split_seed: int = 0  # seed of the episode shuffle that picks the validation episodes
    train_fraction: float = 1.0  # train on the first share of the training episodes (data-scale curves)


MixedPrecision = Literal["auto", "no", "fp16", "bf16"]  # named: draccus reads no help beside a quoted annotation
CacheViews = Literal["auto", "all", "camera", "on_the_fly"]  # models.embeddings.plan.plan_caches


@dataclass
class PolicyChoice:
    # Which policy; every other --policy.<field> is a field of that policy's config (see its docstring).
    type: PolicyType = "lclaa"


@dataclass
class TrainConfig:
    dataset: TrainDatasetConfig = field(default_factory=TrainDatasetConfig)
    policy: PolicyChoice = field(default_factory=PolicyChoice)
    output_dir: Path = Path("outputs/train/lclaa")  # checkpoints, logs and the loss curve (must be new unless resume)
    epochs: int = 10  # passes over the training episodes (paper: 10)
    steps: int | None = None  # stop after this many optimizer steps (smoke runs); default: all epochs
    batch_size: int = 64  # frames per step (each brings its views: 5 samples per frame on augmented data)
    num_workers: int = 2  # DataLoader worker processes
    cache: bool = True  # read backbone features from the embedding cache (built on first use) when it fits
    cache_views: CacheViews = "auto"  # cache all views, the camera view (others on the fly) or none; auto: what fits
    cache_dir: Path | None = None  # where caches live; default $LCLA_CACHE or ~/.cache/lcla/embeddings
    # cache_dir of a dataset whose episodes are this one's first (an aggregate that appended episodes to it, as
    # lcla-align-online's rounds do): a new cache copies its rows (checked) and encodes only the frames after them
    cache_prefix_dir: Path | None = None
    mixed_precision: MixedPrecision = "auto"  # auto: bf16 on a CUDA GPU, none on CPU
    log_every: int = 10  # steps between train_log.csv rows (and TensorBoard points)
    save_every: int | None = None  # steps between checkpoints besides each epoch's end (None: epoch ends only)
    seed: int = 0  # torch, numpy and Python seeds (and the DataLoader shuffle)
    resume: bool = False  # continue from output_dir/checkpoints/last
    init_from: Path | None = None  # warm start: this checkpoint's config and weights, a fresh optimizer at step 0
    progress: bool = True  # tqdm progress bar
    push_to_hub: bool = False  # upload the last checkpoint's pretrained_model (and its card) to hub_repo_id
    hub_repo_id: str | None = None  # the Hub model repo for --push_to_hub, <user>/<name>
    allow_single_view: bool = False  # train on a dataset without augmented views (one view) instead of refusing it


class TrainError(ValueError):
    """An expected failure of lcla-train (bad dataset split, existing output, nothing to resume)."""
