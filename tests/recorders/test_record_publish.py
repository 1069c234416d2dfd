"""Several shards become one dataset by renaming their files into place (``publish_shards``): the result
holds what LeRobot's aggregation of the same shards holds (``merge_shards``), LeRobot's reader reads it
with consecutive episodes and a correct ``index``, and a publish stopped anywhere is finished by the next
call."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from lcla_data import schema

FRAMES = 120  # six 20-frame episodes, three per shard


@pytest.fixture(scope="module")
def shards(tmp_path_factory, tiny_record_config) -> list[Path]:
    """Two finished crash-safe shards of one two-worker recording (read-only: copy before publishing)."""
    from recorders.record import record_shard

    work = tmp_path_factory.mktemp("shards")
    cfg = tiny_record_config(work / "unused", num_workers=2, num_frames=FRAMES).resolved()
    roots = [work / f"shard-{i:02d}" for i in range(2)]
    for i, root in enumerate(roots):
        record_shard(cfg, i, root, FRAMES // 2)
    return roots


def _copy(shards: list[Path], dst: Path) -> list[Path]:
    return [Path(shutil.copytree(s, dst / s.name)) for s in shards]


def _table(root: Path):
    import pyarrow.parquet as pq

    from lcla_data.integrity import episodes_files

    data = pq.read_table(sorted((root / "data").rglob("*.parquet")))
    episodes = pq.read_table([p for p, _, _ in episodes_files(root)])
    return data, episodes


def _frames(root: Path, episode: int) -> np.ndarray:
    from lerobot.datasets import LeRobotDataset

    ds = LeRobotDataset(f"local/{root.name}", root=root)
    row = ds.meta.episodes[episode]
    return np.stack(
        [ds[i][schema.image_key()].numpy() for i in range(row["dataset_from_index"], row["dataset_to_index"], 7)]
    )


@pytest.mark.slow
def test_renamed_shards_hold_what_lerobot_s_aggregation_of_them_holds(shards, tmp_path):
    from lerobot.datasets import LeRobotDataset

    from lcla_data.dataset import check_dataset
    from lcla_data.integrity import pointer_problems
    from lcla_data.shards import merge_shards, publish_shards

    aggregated = merge_shards(_copy(shards, tmp_path / "a"), tmp_path / "aggregated", "lcla/test")
    copies = _copy(shards, tmp_path / "b")
    published = publish_shards(copies, tmp_path / "b" / "published")
    assert pointer_problems(published) == []
    check_dataset(published)

    data, episodes = _table(published)
    ref_data, ref_episodes = _table(aggregated)
    assert data.num_rows == FRAMES
    assert data.column_names == ref_data.column_names
    for name in data.column_names:  # every value, renumbered columns included, equals LeRobot's merge
        assert data.column(name).to_pylist() == ref_data.column(name).to_pylist(), name
    import pyarrow.parquet as pq

    # the types and the HF features metadata stay the writer's (LeRobot's merge turns fixed-size lists into lists)
    assert data.schema == pq.read_schema(next((shards[1] / "data").rglob("*.parquet")))
    assert np.array_equal(data.column("index").to_numpy(), np.arange(FRAMES))
    for name in (
        "episode_index",
        "tasks",
        "length",
        "dataset_from_index",
        "dataset_to_index",
        "stats/index/min",
        "stats/index/max",
        "stats/episode_index/mean",
        "stats/task_index/max",
    ):
        assert episodes.column(name).to_pylist() == ref_episodes.column(name).to_pylist(), name
    video = f"videos/{schema.image_key()}/"  # LeRobot packs the videos; here each episode keeps its own file
    assert episodes.column(video + "from_timestamp").to_pylist() == [0.0] * 6
    assert episodes.column(video + "file_index").to_pylist() == list(range(6))
    np.testing.assert_allclose(episodes.column(video + "to_timestamp").to_numpy(), 20 / schema.FPS)
    assert len(list((published / "videos").rglob("*.mp4"))) == 6  # one per episode, moved, not packed

    stats, ref_stats = (json.loads((r / "meta" / "stats.json").read_text()) for r in (published, aggregated))
    for key in (schema.STATE, schema.latent_key(128), schema.image_key()):
        for stat in ("min", "max", "mean", "std", "q50"):
            np.testing.assert_allclose(stats[key][stat], ref_stats[key][stat], rtol=1e-6, atol=1e-9)
    assert stats["index"]["min"] == [0] and stats["index"]["max"] == [FRAMES - 1]  # shifted, not per shard
    assert stats["episode_index"]["max"] == [5]

    ds = LeRobotDataset("local/published", root=published)
    assert ds.num_episodes == 6 and len(ds) == FRAMES
    seeds = []
    for e in range(6):
        row = ds.meta.episodes[e]
        item = ds[int(row["dataset_from_index"])]
        assert (int(item["episode_index"]), int(item["frame_index"])) == (e, 0)
        seeds.append(int(item[schema.EPISODE_SEED]))
    assert seeds == [0, 2, 4, 1, 3, 5]  # shard 0's episodes, then shard 1's
    for e in (0, 4):
        np.testing.assert_array_equal(_frames(published, e), _frames(aggregated, e))
    assert not any(p.is_file() for s in copies for p in (s / "data").rglob("*"))  # moved out, not copied


def test_a_publish_stopped_between_moves_is_finished_by_the_next_call(shards, tmp_path, monkeypatch):
    import lcla_data.shards
    from lcla_data.integrity import pointer_problems
    from lcla_data.shards import publish_shards

    reference = publish_shards(_copy(shards, tmp_path / "ref"), tmp_path / "ref" / "published")
    copies = _copy(shards, tmp_path / "run")
    dst = tmp_path / "run" / "published"
    original, calls = lcla_data.shards._apply_move, []

    def stopped(move):
        if len(calls) == 8:  # past shard 0's files: a renumbered data file of shard 1 is next
            raise KeyboardInterrupt
        calls.append(move)
        original(move)

    monkeypatch.setattr(lcla_data.shards, "_apply_move", stopped)
    with pytest.raises(KeyboardInterrupt):
        publish_shards(copies, dst)
    assert (dst.with_name("published.publish.json")).is_file()
    monkeypatch.undo()
    publish_shards(copies, dst)
    assert pointer_problems(dst) == []
    data, episodes = _table(dst)
    ref_data, ref_episodes = _table(reference)
    assert data.equals(ref_data) and episodes.equals(ref_episodes)


@pytest.mark.slow
def test_a_two_worker_recording_is_published_by_renaming_not_merging(tmp_path, two_worker_dataset, tiny_record_config):
    from lcla_data.dataset import open_dataset
    from recorders.expert import FrozenExpert
    from recorders.rollout import Roller

    root = two_worker_dataset  # recorded with merge_shards refusing to run (tests/conftest.py)
    ds = open_dataset(root)
    assert ds.num_episodes == 4 and len(ds) == 80
    info = json.loads((root / "meta" / "info.json").read_text())
    assert (info["data_files_size_in_mb"], info["video_files_size_in_mb"]) == (100, 200)
    assert len(list((root / "data").rglob("*.parquet"))) == 4
    assert not root.with_name("two.partial").exists()

    data, _ = _table(root)
    column = {name: np.stack(data.column(name).to_numpy(zero_copy_only=False)) for name in data.column_names}
    assert np.array_equal(column["index"], np.arange(80))
    assert np.array_equal(column["episode_index"], np.repeat(np.arange(4), 20))
    expert = FrozenExpert.random(seed=0)  # the tiny recordings' expert
    np.testing.assert_allclose(column[schema.latent_key(128)], expert.encode(column[schema.STATE], 128), atol=1e-5)
    # episode 2 is shard 1's first (seed 1): simulated again, it is the same episode, image included
    again = Roller(tiny_record_config(tmp_path / "unused", num_workers=2).resolved(), 1).episode(0)
    rows = column["episode_index"] == 2
    for key in (schema.STATE, schema.ACTION, schema.latent_key(512), schema.ROBOT_POSE):
        np.testing.assert_array_equal(column[key][rows], again.frames[key], err_msg=key)
    first = ds[int(np.flatnonzero(rows)[0])][schema.image_key()].numpy()  # decoded, H.264: close, not equal
    assert np.abs(first * 255 - again.frames[schema.image_key()][0].transpose(2, 0, 1)).mean() < 8


def test_a_two_worker_recording_with_a_missing_expert_fails_before_writing(tmp_path, record_tiny):
    root = tmp_path / "nope"
    with pytest.raises(FileNotFoundError, match="expert checkpoint file not found"):  # from the helper process
        record_tiny(root, num_workers=2, random_expert_seed=None, expert=str(tmp_path / "missing"))
    assert not root.exists() and not root.with_name("nope.partial").exists()
