"""``lcla-augment``: four seeded torchvision-v2 views per frame, written as a LeRobot dataset."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lcla_data import schema


def test_augmented_dataset_loads_with_lerobot_and_keeps_every_frame(shared_dataset, augmented):
    from lerobot.datasets import LeRobotDataset

    src = LeRobotDataset("lcla/src", root=shared_dataset)
    out = LeRobotDataset("lcla/aug", root=augmented)
    assert out.num_episodes == src.num_episodes and len(out) == len(src)
    keys = [schema.augmented_key(v) for v in range(4)]
    assert all(k in out.meta.video_keys for k in keys)
    for i in (0, 27, len(out) - 1):
        a, b = src[i], out[i]
        for k in (schema.STATE, schema.ACTION, schema.latent_key(256), "index", "episode_index"):
            assert torch.equal(a[k], b[k])
        assert a["task"] == b["task"]


def test_views_have_the_original_shape_and_differ_from_it_and_each_other(augmented):
    from lerobot.datasets import LeRobotDataset

    out = LeRobotDataset("lcla/aug", root=augmented)
    item = out[33]
    original = item[schema.image_key()]
    views = [item[schema.augmented_key(v)] for v in range(4)]
    for view in views:
        assert view.shape == original.shape == (3, 64, 64)
        assert (view - original).abs().mean() > 0.02
    assert all((views[i] - views[j]).abs().mean() > 0.01 for i in range(4) for j in range(i + 1, 4))


def test_augment_views_are_reproducible_for_a_seed():
    from lcla_data.augment import augment_views

    frames = torch.from_numpy(np.random.default_rng(0).integers(0, 255, (3, 3, 48, 48), dtype=np.uint8))
    first = augment_views(frames, 4, [0, 5])
    assert first.shape == (3, 4, 3, 48, 48) and first.dtype == torch.uint8
    assert torch.equal(first, augment_views(frames, 4, [0, 5]))
    assert not torch.equal(first, augment_views(frames, 4, [1, 5]))


def test_augment_refuses_an_existing_destination(shared_dataset, augmented):
    from lcla_data.augment import AugmentConfig, augment_dataset

    with pytest.raises(FileExistsError, match="already exists"):
        augment_dataset(AugmentConfig(src=shared_dataset, dst=augmented, progress=False))
