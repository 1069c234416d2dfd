"""Shared test set-up: headless rendering, no Hub, and the tiny recordings the record, augment and browse tests share.

Every dataset is small: 64x64 images, a random frozen expert (no training needed), 20-step episodes.
``shared_dataset`` records one dataset per test session (read-only for the tests that use it);
``record_tiny(root, **overrides)`` records another with the same tiny settings. Checkpoints, each built once per
session (read-only; copy one to change it): ``policy_checkpoints`` (untrained tiny lcla policies over the tiny
``eval_backbone``), ``stock_checkpoint`` (an untrained stock ACT) and ``tiny_act`` (a stock ACT ``lerobot-train``
trained for two steps); ``tests/tiny_checkpoints.py`` builds the first two.

Under pytest-xdist (``make test``: ``-n 2``) the session's expensive artefacts are built once for all workers,
not once per worker: ``build_once(name, build)`` (a fixture) gives the directory the first worker filled.
Markers (pyproject.toml): ``slow`` (over ~10 s on two quiet cores) and ``e2e`` (a whole command or pipeline);
``make test-fast`` leaves both out.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import pytest  # noqa: E402

# Module-scoped fixtures, in the scopes pytest builds once per worker for the tests that share them.
_SHARED_SCOPES = ("module", "package", "class")


def _needs_one_worker(item: pytest.Item) -> bool:
    """True when ``item`` takes a fixture built once per module (or class): the module's tests that take one then
    run on one worker, so the fixture is still built once."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return False
    return any(defs[-1].scope in _SHARED_SCOPES for defs in info.name2fixturedefs.values() if defs)


def _weight(item: pytest.Item) -> int:
    """Scheduling weight from the marks: 2 slow, 1 end to end, 0 neither."""
    return 2 if item.get_closest_marker("slow") else 1 if item.get_closest_marker("e2e") else 0


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Work units for ``make test``'s ``--dist loadgroup``, heaviest first.

    A test carrying an ``xdist_group`` mark keeps it (``tests/docs/test_docs.py``: one group per page, whose blocks
    run in order in one scratch directory); a test that takes a module-scoped fixture joins its module's group;
    every other test is a unit of its own, so a heavy file no longer pins one worker. Units are then ordered
    by their heaviest test (slow, then end to end, then the rest; collection order within a rank, and within a
    unit): xdist hands units out in this order (``--no-loadscope-reorder``), so the long ones start first and the
    many short ones fill both workers to the end."""
    units: dict[str, list[pytest.Item]] = {}
    for item in items:
        if item.get_closest_marker("xdist_group") is None and _needs_one_worker(item):
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))
        group = item.get_closest_marker("xdist_group")
        key = (group.args[0] if group.args else group.kwargs.get("name", "default")) if group else item.nodeid
        units.setdefault(str(key), []).append(item)
    ranked = sorted(units.values(), key=lambda unit: -max(_weight(item) for item in unit))
    items[:] = [item for unit in ranked for item in unit]


TINY_EXPERT_SEED = 0
TINY_FRAMES = 60  # three 20-step episodes


def _tiny_record_config(root: Path, **overrides):
    """``RecordConfig`` of a tiny recording (in-process rollouts: no producer start-up per recording)."""
    from lcla_data import schema
    from recorders.record import RecordConfig
    from recorders.sim import EnvConfig

    env = EnvConfig(image_size=(64, 64), episode_seconds=20 / schema.FPS)
    fields = {
        "random_expert_seed": TINY_EXPERT_SEED,
        "keep": "all",
        "progress": False,
        "pipeline": False,
        "num_frames": TINY_FRAMES,
        "env": env,
        **overrides,
    }
    return RecordConfig(root=root, **fields)


def _record_tiny(root: Path, **overrides) -> Path:
    from recorders.record import record_dataset

    return record_dataset(_tiny_record_config(root, **overrides))


def _build_once(factory: pytest.TempPathFactory, name: str, build: Callable[[Path], Any]) -> Path:
    """``directory``, filled by ``build(directory)`` once per test session. Under pytest-xdist the directory sits in
    the session's base temp dir, which every worker shares: the first worker to ask builds it holding a file
    lock (a crashed build leaves no ``.done`` mark, so the next asker starts again); the others wait for the
    lock and reuse it. Without xdist it is a plain ``mktemp``."""
    if os.environ.get("PYTEST_XDIST_WORKER") is None:
        directory = factory.mktemp(name)
        build(directory)
        return directory
    from filelock import FileLock

    shared = factory.getbasetemp().parent  # <basetemp>/popen-gw<N>: its parent is the session's, shared
    directory, done = shared / name, shared / f"{name}.done"
    with FileLock(shared / f"{name}.lock"):
        if not done.exists():
            shutil.rmtree(directory, ignore_errors=True)
            directory.mkdir()
            build(directory)
            done.touch()
    return directory


@pytest.fixture(scope="session")
def build_once(tmp_path_factory: pytest.TempPathFactory) -> Callable[[str, Callable[[Path], Any]], Path]:
    """``build_once(name, build)``: a directory ``build(directory)`` filled once for the whole test session, every
    xdist worker included (what it holds is read-only to the tests)."""
    return lambda name, build: _build_once(tmp_path_factory, name, build)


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
def shared_dataset(build_once) -> Path:
    """Three 20-frame episodes of Room A, recorded once per session (read-only)."""
    return build_once("lcla-shared", lambda directory: _record_tiny(directory / "tiny")) / "tiny"


@pytest.fixture(scope="session")
def tiny_shard(build_once) -> Path:
    """``shared_dataset``'s three episodes as one crash-safe shard leaves them, not published (one episodes, data
    and video file per episode), recorded once per session (read-only: copy it to publish or spoil it)."""
    from recorders.record import record_shard

    def build(directory: Path) -> None:
        cfg = _tiny_record_config(directory / "unused").resolved()
        record_shard(cfg, 0, directory / "shard-00", cfg.num_frames)

    return build_once("lcla-shard", build) / "shard-00"


@pytest.fixture(scope="session")
def two_worker_dataset(build_once) -> Path:
    """Four 20-frame episodes recorded by two workers (shard 0: seeds 0, 2; shard 1: seeds 1, 3) and published by
    renaming the shards' files into place, once per session (read-only). LeRobot's aggregation
    (``lcla_data.shards.merge_shards``) must not run while it records: the build fails if it does."""
    import lcla_data.shards

    def refuse(*args, **kwargs):
        raise AssertionError("a two-worker recording merged its shards instead of renaming them into place")

    def build(directory: Path) -> None:
        merge, lcla_data.shards.merge_shards = lcla_data.shards.merge_shards, refuse
        try:
            _record_tiny(directory / "two", num_workers=2, num_frames=80)
        finally:
            lcla_data.shards.merge_shards = merge

    return build_once("lcla-two-workers", build) / "two"


@pytest.fixture(scope="session")
def augmented(shared_dataset: Path, build_once) -> Path:
    """``shared_dataset`` with four augmented views per frame, made once per session (read-only)."""
    from lcla_data.augment import AugmentConfig, augment_dataset

    def build(directory: Path) -> None:
        augment_dataset(AugmentConfig(src=shared_dataset, dst=directory / "tiny_aug", progress=False))

    return build_once("lcla-aug", build) / "tiny_aug"


@pytest.fixture(scope="session")
def tiny_act(augmented: Path, build_once) -> tuple[Path, str]:
    """(``pretrained_model`` dir, log) of a tiny stock ACT that ``lerobot-train`` trained for two steps on
    ``augmented`` (ego camera and ``observation.state`` only), once per session."""
    from stock_helpers import train_tiny_act

    def build(directory: Path) -> None:
        model, log = train_tiny_act(augmented, directory)
        (directory / "model.txt").write_text(str(model))
        (directory / "train.log").write_text(log)

    directory = build_once("lcla-act", build)
    return Path((directory / "model.txt").read_text()), (directory / "train.log").read_text()


@pytest.fixture(scope="session")
def eval_backbone(build_once) -> Path:
    """A tiny real SigLIP backbone checkpoint, saved once per session (read-only)."""
    from models.backbones import save_tiny_backbone

    return build_once("eval-backbone", lambda root: save_tiny_backbone(root / "siglip", "siglip")) / "siglip"


@pytest.fixture(scope="session")
def policy_checkpoints(build_once, eval_backbone: Path) -> dict[str, Path]:
    """``{type: pretrained_model dir}``: untrained tiny lclaa, pela and lcbc over ``eval_backbone``, as lcla-train
    saves them (weights, config, processors); once per session, read-only (copy one to change it)."""
    from tiny_checkpoints import POLICY_TYPES, save_tiny_policies

    import models.policies  # noqa: F401  (registers the types, in every worker)

    root = build_once("eval-policies", lambda directory: save_tiny_policies(directory, eval_backbone))
    return {t: root / t / "pretrained_model" for t in POLICY_TYPES}


@pytest.fixture(scope="session")
def stock_checkpoint(build_once) -> Path:
    """An untrained stock LeRobot ACT ``pretrained_model`` (64x64 ego camera and ``observation.state``), saved in
    process once per session (read-only): what ``tiny_act`` trains, without the two training steps."""
    from tiny_checkpoints import save_tiny_stock_act

    return build_once("stock-act", lambda d: save_tiny_stock_act(d / "pretrained_model")) / "pretrained_model"
