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
    from lcla_data.augmentations import augment_views

    frames = torch.from_numpy(np.random.default_rng(0).integers(0, 255, (3, 3, 48, 48), dtype=np.uint8))
    first = augment_views(frames, 4, [0, 5])
    assert first.shape == (3, 4, 3, 48, 48) and first.dtype == torch.uint8
    assert torch.equal(first, augment_views(frames, 4, [0, 5]))
    assert not torch.equal(first, augment_views(frames, 4, [1, 5]))


def test_augment_refuses_an_existing_destination(shared_dataset, augmented):
    from lcla_data.augment import AugmentConfig, augment_dataset

    with pytest.raises(FileExistsError, match="already exists"):
        augment_dataset(AugmentConfig(src=shared_dataset, dst=augmented, progress=False))


@pytest.mark.slow
def test_a_subset_gets_the_same_views_and_renumbered_rows(shared_dataset, augmented, tmp_path):
    import json

    from lerobot.datasets import LeRobotDataset

    from lcla_data.augment import AugmentConfig, augment_dataset
    from lcla_data.integrity import pointer_problems

    sub = augment_dataset(AugmentConfig(src=shared_dataset, dst=tmp_path / "sub", episodes=[2], progress=False))
    full, part = LeRobotDataset("lcla/aug", root=augmented), LeRobotDataset("lcla/sub", root=sub)
    assert part.num_episodes == 1 and len(part) == 20 and pointer_problems(sub) == []
    for i in (0, 7, 19):
        a, b = full[40 + i], part[i]
        assert (int(b["index"]), int(b["episode_index"]), int(b["frame_index"])) == (i, 0, i)
        assert torch.equal(a[schema.STATE], b[schema.STATE]) and a["task"] == b["task"]
        assert torch.equal(a[schema.image_key()], b[schema.image_key()])  # the source's video, copied
        for key in (schema.augmented_key(v) for v in range(4)):  # seeded per (seed, episode, view); the
            assert (a[key] - b[key]).abs().mean() < 0.02  # encoder's context differs: equal up to the codec
    stats = json.loads((sub / "meta" / "stats.json").read_text())
    assert stats["index"]["max"] == [19] and stats["episode_index"]["max"] == [0]
    assert all(schema.augmented_key(v) in stats for v in range(4))


def test_the_batched_views_follow_the_recipe():
    from lcla_data.augmentations import augmented_view

    flat = torch.full((64, 3, 48, 48), 128, dtype=torch.uint8)  # a grey image: only colour, noise, erasing show
    view = augmented_view(flat, [0, 0], 0).float()
    assert view.shape == flat.shape and view.dtype == torch.float32
    assert (view.std(dim=(1, 2, 3)) > 1).float().mean() > 0.2  # noise or erasing on a fair share of frames
    assert not torch.equal(augmented_view(flat, [0, 0], 0), augmented_view(flat, [0, 0], 1))  # views independent


def test_image_stats_match_lerobot_s_running_estimate():
    from lerobot.datasets.compute_stats import RunningQuantileStats

    from lcla_data.video import image_stats

    rng = np.random.default_rng(0)
    frames = [np.clip(rng.normal(100 + 10 * c, 30, (32, 40, 3)), 0, 255).astype(np.uint8) for c in range(6)]
    ours = image_stats(frames)
    tracker = RunningQuantileStats()
    for frame in frames:
        tracker.update(frame.reshape(-1, 3))
    theirs = tracker.get_statistics()
    assert set(ours) == set(theirs) and ours["count"].tolist() == theirs["count"].tolist()
    for key in ("min", "max", "mean"):
        np.testing.assert_allclose(ours[key], theirs[key], atol=1e-6)
    np.testing.assert_allclose(ours["std"], theirs["std"], rtol=1e-3)
    for key in ("q01", "q10", "q50", "q90", "q99"):
        np.testing.assert_allclose(ours[key], theirs[key], atol=1.0)


@pytest.mark.slow
def test_two_engine_tasks_write_the_episodes_and_views_of_one_process(shared_dataset, augmented, tmp_path):
    """``--executor.tasks 2``: two ranges of episodes augmented as datatrove tasks (the local executor, one at a
    time) and published as one dataset hold what the one-process run holds."""
    import json

    from lerobot.datasets import LeRobotDataset

    from lcla_data.augment import AugmentConfig, main
    from lcla_data.engine import ExecutorConfig
    from lcla_data.integrity import pointer_problems

    dst = tmp_path / "two"
    main([f"--src={shared_dataset}", f"--dst={dst}", "--progress=false", "--executor.tasks=2", "--executor.workers=1"])
    one, two = LeRobotDataset("lcla/aug", root=augmented), LeRobotDataset("lcla/two", root=dst)
    assert two.num_episodes == one.num_episodes == 3 and len(two) == len(one) and pointer_problems(dst) == []
    for i in (0, 19, 20, 45, len(one) - 1):  # both sides of the ranges' boundary (episodes [0] and [1, 2])
        a, b = one[i], two[i]
        for key in (schema.STATE, schema.latent_key(256), "index", "episode_index", "frame_index"):
            assert torch.equal(a[key], b[key]), key
        assert a["task"] == b["task"]
        for key in (schema.augmented_key(v) for v in range(4)):
            assert (a[key] - b[key]).abs().mean() < 0.02  # the same views, up to the codec's context
    meta = json.loads((dst / schema.AUGMENT_META).read_text())
    assert meta["episodes"] == [0, 1, 2] and meta["tasks"] == 2
    assert not dst.with_name("two.partial").exists()
    with pytest.raises(FileExistsError, match="already exists"):
        from lcla_data.augment import augment_on_engine

        augment_on_engine(AugmentConfig(src=shared_dataset, dst=dst, executor=ExecutorConfig(tasks=2)))
