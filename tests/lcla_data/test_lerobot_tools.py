"""LeRobot's own dataset tools accept lcla recordings: delete episodes, split train/val, merge the splits
back, remove a feature, recompute stats. Each result loads with ``LeRobotDataset`` with consistent counts,
the first frame of every episode decodes and every ``meta/episodes`` pointer resolves.

Two inputs: the merged recording ``lcla-record`` publishes (through the ``lerobot-edit-dataset``
console script, as a user runs it) and one crash-safe shard as ``ShardWriter`` leaves it, one episodes,
data and video file per episode (through ``lerobot.datasets.dataset_tools``)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lcla_data import schema
from lcla_data.integrity import episodes_files, pointer_problems

EDIT = Path(sys.executable).with_name("lerobot-edit-dataset")


def _load(root: Path):
    from lerobot.datasets import LeRobotDataset

    return LeRobotDataset(f"local/{root.name}", root=root)


def _assert_consistent(root: Path, seeds: list[int], frames_per_episode: int = 20):
    """``root`` loads with the episodes of these seeds, in order; every episode's first frame decodes."""
    ds = _load(root)
    assert ds.num_episodes == len(seeds) and len(ds) == frames_per_episode * len(seeds)
    info = json.loads((root / "meta" / "info.json").read_text())
    assert (info["total_episodes"], info["total_frames"]) == (len(seeds), len(ds))
    for e, seed in enumerate(seeds):
        item = ds[int(ds.meta.episodes[e]["dataset_from_index"])]
        assert (int(item["episode_index"]), int(item["frame_index"])) == (e, 0)
        assert int(item[schema.EPISODE_SEED]) == seed
        image = item[schema.image_key()]
        assert tuple(image.shape) == (3, 64, 64) and float(image.std()) > 0  # decoded, not blank
    assert pointer_problems(root) == []
    return ds


def _edit(tmp: Path, *args: str) -> None:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_LEROBOT_HOME": str(tmp / "hf_home")}
    out = subprocess.run([str(EDIT), *args], capture_output=True, text=True, timeout=300, env=env, cwd=tmp)
    assert out.returncode == 0, out.stderr[-3000:]


def _state_mean(root: Path) -> np.ndarray:
    import pyarrow.parquet as pq

    table = pq.read_table(sorted((root / "data").rglob("*.parquet")), columns=[schema.ROBOT_STATE])
    return np.stack(table.column(schema.ROBOT_STATE).to_numpy(zero_copy_only=False)).mean(0)


@pytest.mark.slow
@pytest.mark.e2e
def test_lerobot_edit_dataset_cli_on_a_recording(shared_dataset, tmp_path):
    src = shared_dataset
    seeds = [0, 1, 2]
    _assert_consistent(src, seeds)

    _edit(
        tmp_path,
        "--repo_id",
        "local/tiny",
        "--root",
        str(src),
        "--new_root",
        str(tmp_path / "deleted"),
        "--operation.type",
        "delete_episodes",
        "--operation.episode_indices",
        "[1]",
    )
    _assert_consistent(tmp_path / "deleted", [0, 2])

    _edit(
        tmp_path,
        "--repo_id",
        "local/tiny",
        "--root",
        str(src),
        "--new_root",
        str(tmp_path / "splits"),
        "--operation.type",
        "split",
        "--operation.splits",
        '{"train": [0, 2], "val": [1]}',
    )
    _assert_consistent(tmp_path / "splits" / "train", [0, 2])
    _assert_consistent(tmp_path / "splits" / "val", [1])

    roots = [str(tmp_path / "splits" / s) for s in ("train", "val")]
    _edit(
        tmp_path,
        "--new_repo_id",
        "local/merged",
        "--new_root",
        str(tmp_path / "merged"),
        "--operation.type",
        "merge",
        "--operation.repo_ids",
        "['local/train', 'local/val']",
        "--operation.roots",
        str(roots),
    )
    _assert_consistent(tmp_path / "merged", [0, 2, 1])

    removed = schema.latent_key(512)
    _edit(
        tmp_path,
        "--repo_id",
        "local/merged",
        "--root",
        str(tmp_path / "merged"),
        "--new_root",
        str(tmp_path / "removed"),
        "--operation.type",
        "remove_feature",
        "--operation.feature_names",
        f"['{removed}']",
    )
    ds = _assert_consistent(tmp_path / "removed", [0, 2, 1])
    assert removed not in ds.meta.features and schema.latent_key(256) in ds.meta.features

    _edit(
        tmp_path,
        "--repo_id",
        "local/deleted",
        "--root",
        str(tmp_path / "deleted"),
        "--new_root",
        str(tmp_path / "restats"),
        "--operation.type",
        "recompute_stats",
    )
    stats = json.loads((tmp_path / "restats" / "meta" / "stats.json").read_text())
    np.testing.assert_allclose(
        stats[schema.ROBOT_STATE]["mean"], _state_mean(tmp_path / "deleted"), rtol=1e-5, atol=1e-6
    )
    _assert_consistent(tmp_path / "restats", [0, 2])


@pytest.fixture
def shard(tiny_shard) -> Path:
    """Three 20-frame episodes recorded by one shard writer, not merged (the session's, read-only)."""
    return tiny_shard


def test_a_shard_has_one_episodes_file_per_episode_and_resolves(shard):
    assert len(episodes_files(shard)) == 3
    _assert_consistent(shard, [0, 1, 2])


@pytest.mark.slow
def test_lerobot_dataset_tools_on_a_shard_with_several_episodes_files(shard, tmp_path):
    from lerobot.datasets.dataset_tools import (
        delete_episodes,
        merge_datasets,
        recompute_stats,
        remove_feature,
        split_dataset,
    )

    delete_episodes(_load(shard), [1], output_dir=tmp_path / "deleted", repo_id="local/deleted")
    _assert_consistent(tmp_path / "deleted", [0, 2])

    split_dataset(_load(shard), {"train": [0, 2], "val": [1]}, output_dir=tmp_path / "splits")
    _assert_consistent(tmp_path / "splits" / "train", [0, 2])
    _assert_consistent(tmp_path / "splits" / "val", [1])

    merge_datasets(
        [_load(tmp_path / "splits" / s) for s in ("train", "val")], "local/merged", output_dir=tmp_path / "merged"
    )
    _assert_consistent(tmp_path / "merged", [0, 2, 1])

    ds = remove_feature(_load(shard), schema.latent_key(512), output_dir=tmp_path / "removed", repo_id="local/removed")
    assert schema.latent_key(512) not in ds.meta.features
    _assert_consistent(tmp_path / "removed", [0, 1, 2])

    recompute_stats(_load(tmp_path / "deleted"))
    stats = json.loads((tmp_path / "deleted" / "meta" / "stats.json").read_text())
    np.testing.assert_allclose(
        stats[schema.ROBOT_STATE]["mean"], _state_mean(tmp_path / "deleted"), rtol=1e-5, atol=1e-6
    )


def test_a_failed_shard_merge_leaves_no_output(shard, tmp_path):
    import shutil

    from lcla_data.shards import merge_shards

    broken = Path(shutil.copytree(shard, tmp_path / "broken"))
    next((broken / "videos").rglob("file-001.mp4")).unlink()  # episode 1's video
    with pytest.raises(Exception, match="file-001.mp4"):
        merge_shards([broken], tmp_path / "merged", "local/merged")
    assert not (tmp_path / "merged").exists()


@pytest.mark.slow
@pytest.mark.e2e
def test_lerobot_edit_dataset_cli_on_a_two_worker_recording(tmp_path, two_worker_dataset):
    """Two shards renamed into one dataset (``publish_shards``): delete an episode of each shard, split off
    one episode of the second shard, and the results stay consistent."""
    src = two_worker_dataset  # seeds 0, 2 (shard 0), 1, 3 (shard 1)
    _assert_consistent(src, [0, 2, 1, 3])
    _edit(
        tmp_path,
        "--repo_id",
        "local/two",
        "--root",
        str(src),
        "--new_root",
        str(tmp_path / "deleted"),
        "--operation.type",
        "delete_episodes",
        "--operation.episode_indices",
        "[1, 2]",
    )
    _assert_consistent(tmp_path / "deleted", [0, 3])
    _edit(
        tmp_path,
        "--repo_id",
        "local/two",
        "--root",
        str(src),
        "--new_root",
        str(tmp_path / "splits"),
        "--operation.type",
        "split",
        "--operation.splits",
        '{"train": [0, 1, 2], "val": [3]}',
    )
    _assert_consistent(tmp_path / "splits" / "train", [0, 2, 1])
    _assert_consistent(tmp_path / "splits" / "val", [3])
