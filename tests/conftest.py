"""Shared test set-up: headless rendering, no Hub, and the tiny recordings the record, augment and browse tests share.

Every dataset is small: 64x64 images, a random frozen expert (no training needed), 20-step episodes.
``shared_dataset`` records one dataset per test session (read-only for the tests that use it);
``record_tiny(root, **overrides)`` records another with the same tiny settings. Checkpoints, each built once per
session (read-only; copy one to change it): ``policy_checkpoints`` (untrained tiny lcla policies over the tiny
``eval_backbone``), ``stock_checkpoint`` (an untrained stock ACT) and ``tiny_act`` (a stock ACT ``lerobot-train``
trained for two steps); ``tests/tiny_checkpoints.py`` builds the first two.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import pytest  # noqa: E402

TINY_EXPERT_SEED = 0
TINY_FRAMES = 60  # three 20-step episodes


def _tiny_record_config(root: Path, **overrides):
    """``RecordConfig`` of a tiny recording (in-process rollouts: no producer start-up per recording)."""
    from lcla_data import schema
    from recorders.record import RecordConfig
    from recorders.sim import EnvConfig

    env = EnvConfig(image_size=(64, 64), episode_seconds=20 / schema.FPS)
    fields = {"random_expert_seed": TINY_EXPERT_SEED, "keep": "all", "progress": False, "pipeline": False,
              "num_frames": TINY_FRAMES, "env": env, **overrides}
    return RecordConfig(root=root, **fields)


def _record_tiny(root: Path, **overrides) -> Path:
    from recorders.record import record_dataset

    return record_dataset(_tiny_record_config(root, **overrides))


@pytest.fixture(scope="session")
def tiny_record_config() -> Callable[..., Any]:
    """``tiny_record_config(root, **overrides)``: the ``RecordConfig`` ``record_tiny`` records with. Take
    helpers as fixtures: ``from conftest import ...`` finds whichever conftest pytest loaded last."""
    return _tiny_record_config


@pytest.fixture(scope="session")
def record_tiny() -> Callable[..., Path]:
    """``record_tiny(root, **RecordConfig overrides)`` records a tiny dataset at ``root``."""
    return _record_tiny


@pytest.fixture(scope="session")
def shared_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three 20-frame episodes of Room A, recorded once per session (read-only)."""
    return _record_tiny(tmp_path_factory.mktemp("lcla-shared") / "tiny")


@pytest.fixture(scope="session")
def augmented(shared_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``shared_dataset`` with four augmented views per frame, made once per session (read-only)."""
    from lcla_data.augment import AugmentConfig, augment_dataset

    return augment_dataset(AugmentConfig(src=shared_dataset, dst=tmp_path_factory.mktemp("lcla-aug") / "tiny_aug",
                                         progress=False))


@pytest.fixture(scope="session")
def tiny_act(augmented: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """(``pretrained_model`` dir, log) of a tiny stock ACT that ``lerobot-train`` trained for two steps on
    ``augmented`` (ego camera and ``observation.state`` only), once per session."""
    from stock_helpers import train_tiny_act

    return train_tiny_act(augmented, tmp_path_factory.mktemp("lcla-act"))


@pytest.fixture(scope="session")
def eval_backbone(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny real SigLIP backbone checkpoint, saved once per session (read-only)."""
    from models.backbones import save_tiny_backbone

    return save_tiny_backbone(tmp_path_factory.mktemp("eval-backbone") / "siglip", "siglip")


@pytest.fixture(scope="session")
def policy_checkpoints(tmp_path_factory: pytest.TempPathFactory, eval_backbone: Path) -> dict[str, Path]:
    """``{type: pretrained_model dir}``: untrained tiny lclaa, pela and lcbc over ``eval_backbone``, as lcla-train
    saves them (weights, config, processors); once per session, read-only (copy one to change it)."""
    from tiny_checkpoints import save_tiny_policies

    return save_tiny_policies(tmp_path_factory.mktemp("eval-policies"), eval_backbone)


@pytest.fixture(scope="session")
def stock_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An untrained stock LeRobot ACT ``pretrained_model`` (64x64 ego camera and ``observation.state``), saved in
    process once per session (read-only): what ``tiny_act`` trains, without the two training steps."""
    from tiny_checkpoints import save_tiny_stock_act

    return save_tiny_stock_act(tmp_path_factory.mktemp("stock-act") / "pretrained_model")
