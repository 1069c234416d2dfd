"""Tiny recordings shared by the record, augment and browse tests (a helper module: no tests here).

Every dataset is small: 64x64 images, a random frozen expert (no training needed), 20-step episodes.
``shared_dataset()`` records one dataset per test session and hands the same path to every module.
"""

from __future__ import annotations

import atexit
import functools
import shutil
import tempfile
from pathlib import Path

TINY = {"random_expert_seed": 0, "keep": "all", "image_size": (64, 64), "episode_steps": 20, "progress": False,
        "pipeline": False}  # in-process rollouts: no producer start-up per tiny recording


def record_tiny(root: Path, **overrides) -> Path:
    from recorders.record import RecordConfig, record_dataset

    return record_dataset(RecordConfig(root=root, **{**TINY, "num_frames": 60, **overrides}))


@functools.cache
def shared_dataset() -> Path:
    """Three 20-frame episodes of Room A (read-only for the tests that use it)."""
    tmp = tempfile.mkdtemp(prefix="lcla-test-")
    atexit.register(shutil.rmtree, tmp, True)
    return record_tiny(Path(tmp) / "tiny")
