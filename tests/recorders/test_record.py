"""``lcla-record`` writes LeRobot v3.0 datasets: readable by LeRobot, consistent with the expert,
prompts from the room's set, resumable after SIGKILL, shardable."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from lcla_data import schema


def _columns(root: Path) -> dict[str, np.ndarray]:
    import pyarrow.parquet as pq

    table = pq.read_table(sorted((root / "data").rglob("*.parquet")))
    return {name: np.stack(table.column(name).to_numpy(zero_copy_only=False)) for name in table.column_names}


def test_recorded_dataset_loads_with_lerobot(shared_dataset):
    from lerobot.datasets import LeRobotDataset

    root = shared_dataset
    ds = LeRobotDataset("lcla/test", root=root)
    assert ds.num_episodes == 3 and len(ds) == 60
    item = ds[45]
    assert tuple(item[schema.image_key()].shape) == (3, 64, 64)
    assert tuple(item[schema.STATE].shape) == (schema.STATE_DIM,)
    assert tuple(item[schema.ROBOT_STATE].shape) == (len(schema.ROBOT_STATE_NAMES),)
    assert ds.meta.features[schema.ROBOT_STATE]["names"] == list(schema.ROBOT_STATE_NAMES)
    for dim in schema.LATENT_DIMS:
        assert tuple(item[schema.latent_key(dim)].shape) == (dim,)
    assert item["episode_index"] == 2 and item["frame_index"] == 5


def test_stored_latents_and_actions_match_the_expert(shared_dataset):
    from recorders.expert import FrozenExpert

    expert = FrozenExpert.random(seed=0)  # the tiny recordings' expert (conftest.TINY_EXPERT_SEED)
    cols = _columns(shared_dataset)
    states = cols[schema.STATE].astype(np.float32)
    for dim in schema.LATENT_DIMS:
        stored = cols[schema.latent_key(dim)]
        np.testing.assert_allclose(stored, expert.encode(states, dim), atol=1e-5)
        np.testing.assert_allclose(cols[schema.ACTION], expert.act_from_latent(stored, dim), atol=1e-5)


def test_recorded_proprioception_is_the_state_s_velocity_entries(shared_dataset):
    cols = _columns(shared_dataset)
    np.testing.assert_array_equal(cols[schema.ROBOT_STATE], cols[schema.STATE][:, [4, 6, 7, 8]])
    assert np.abs(cols[schema.ROBOT_STATE]).max() > 0  # the robot moved


def test_every_task_is_in_the_room_prompt_set(shared_dataset):
    import pyarrow.parquet as pq

    from lcla_data.dataset import all_prompts, prompt_set
    from recorders.prompts import room_prompt_set
    from recorders.sim import load_room

    root = shared_dataset
    prompts = prompt_set(root)
    assert prompts == json.loads(json.dumps(room_prompt_set(load_room("room_a"))))
    assert all(len(goal["prompts"]) >= 8 for goal in prompts["goals"].values())
    tasks = set(pq.read_table(root / "meta" / "tasks.parquet").to_pandas().index)
    assert tasks and tasks <= all_prompts(prompts)
    # each episode's task names its own goal's prompt
    cols = _columns(root)
    goal_names = list(prompts["goals"])
    task_table = pq.read_table(root / "meta" / "tasks.parquet").to_pandas()
    index_to_task = {int(i): t for t, i in zip(task_table.index, task_table["task_index"], strict=True)}
    for goal_index, task_index in zip(cols[schema.GOAL_INDEX], cols["task_index"], strict=True):
        goal_prompts = {p["text"] for p in prompts["goals"][goal_names[int(goal_index)]]["prompts"]}
        assert index_to_task[int(task_index)] in goal_prompts


def test_episode_metadata_is_stored_per_frame(shared_dataset):
    cols = _columns(shared_dataset)
    episode = cols["episode_index"]
    assert np.array_equal(np.unique(episode), [0, 1, 2])
    for e in range(3):
        rows = episode == e
        assert set(cols[schema.EPISODE_SEED][rows].ravel()) == {e}  # seed = base seed + attempt
        assert set(cols[schema.GOAL_INDEX][rows].ravel()) == {e}  # goals cycle in spec order
        assert len(set(cols[schema.EPISODE_OUTCOME][rows].ravel())) == 1
        assert cols[schema.EPISODE_OUTCOME][rows][0] in range(len(schema.OUTCOMES))
        assert cols[schema.EPISODE_SHORTEST_PATH][rows][0] > 0
    room = json.loads((shared_dataset / schema.ROOM_META).read_text())
    assert len(room["obstacle_clusters"]) == 50 and len(room["goals"]) == 18
    assert room["success_distance"] == 1.5


def test_record_refuses_an_existing_root_and_leaves_it_untouched(tmp_path, record_tiny):
    root = tmp_path / "taken"
    root.mkdir()
    (root / "keep.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="already exists"):
        record_tiny(root)
    assert [p.name for p in root.iterdir()] == ["keep.txt"]
    assert not (tmp_path / "taken.partial").exists()


REPO = Path(__file__).resolve().parents[2]


def _record_cli(root: Path, *extra: str) -> list[str]:
    args = [
        f"--root={root}",
        "--random_expert_seed=0",
        "--keep=all",
        "--env.image_size=[64,64]",
        f"--env.episode_seconds={20 / schema.FPS}",
        "--env.start_max_path_fraction=null",  # 2 s: no start that far
        "--num_frames=200",
        "--progress=false",
        "--pipeline=true",
    ]
    return [sys.executable, "-m", "recorders.record", *args, *extra]


def _processes_of(root: Path) -> list[int]:
    """Processes whose command line names ``root`` (forks of the recorder carry its arguments)."""
    found = []
    for proc in Path("/proc").iterdir():
        try:
            if proc.name.isdigit() and f"--root={root}".encode() in (proc / "cmdline").read_bytes():
                found.append(int(proc.name))
        except OSError:
            continue
    return found


@pytest.mark.slow
@pytest.mark.e2e
def test_resume_after_sigkill_keeps_completed_episodes_and_finishes(tmp_path):
    from lcla_data.dataset import open_dataset
    from lcla_data.shards import read_progress

    root = tmp_path / "killed"
    shard = root.with_name("killed.partial") / "shard-00"
    env = {**os.environ, "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1"}
    proc = subprocess.Popen(_record_cli(root), env=env, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        while time.time() < deadline:
            progress = read_progress(shard) if shard.exists() else None
            if progress and progress["episodes"] >= 3:
                break
            time.sleep(0.05)
        else:
            pytest.fail("the recorder committed no episode in 120 s")
        time.sleep(0.3)  # land inside the next episode (20 frames take ~0.3-0.5 s here)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        proc.kill()
    deadline = time.time() + 60
    while _processes_of(root) and time.time() < deadline:  # its helpers (rollout producer, engine manager) exit
        time.sleep(0.5)
    assert not _processes_of(root), "a process of the killed run outlived it"
    assert not root.exists()  # the dataset is published only when complete
    committed = read_progress(shard)["episodes"]
    assert 3 <= committed < 10

    out = subprocess.run(
        _record_cli(root, "--resume=true"), env=env, cwd=REPO, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert f"wrote {root}: 10 episodes, 200 frames" in out.stderr  # the CLI's log reaches stderr
    ds = open_dataset(root)
    assert ds.num_episodes == 10 and len(ds) == 200
    cols = _columns(root)
    assert np.array_equal(np.sort(cols["index"]), np.arange(200))  # no duplicate or missing index
    assert np.array_equal(cols["index"], np.arange(200))
    seeds = [int(cols[schema.EPISODE_SEED][cols["episode_index"] == e][0]) for e in range(10)]
    assert seeds == list(range(10))  # the partial episode was re-recorded once, nothing skipped
    assert all((cols["episode_index"] == e).sum() == 20 for e in range(10))


@pytest.mark.slow
def test_pipelined_rollouts_write_the_same_data_as_in_process_ones(tmp_path, shared_dataset, record_tiny):
    root = record_tiny(tmp_path / "pipelined", num_frames=40, pipeline=True)
    piped, inline = _columns(root), _columns(shared_dataset)
    for key in (schema.STATE, schema.ACTION, schema.latent_key(128), schema.ROBOT_POSE, "task_index"):
        np.testing.assert_array_equal(piped[key], inline[key][:40])


@pytest.mark.slow
def test_two_shards_record_seed_disjoint_and_merge(tmp_path, record_tiny):
    from lcla_data.dataset import open_dataset

    root = record_tiny(tmp_path / "sharded", num_workers=2, num_frames=80, pipeline=True)
    ds = open_dataset(root)
    assert ds.num_episodes == 4 and len(ds) == 80
    cols = _columns(root)
    assert np.array_equal(cols["index"], np.arange(80))
    seeds = sorted(int(cols[schema.EPISODE_SEED][cols["episode_index"] == e][0]) for e in range(4))
    assert seeds == [0, 1, 2, 3]  # shard 0: seeds 0, 2; shard 1: seeds 1, 3
    assert not root.with_name("sharded.partial").exists()
    ds[79]  # the last frame decodes from the merged video


def test_an_expert_that_never_succeeds_stops_with_a_clear_error_and_resumes_its_counters(tmp_path, record_tiny):
    from lcla_data.shards import read_progress

    root = tmp_path / "hopeless"
    with pytest.raises(RuntimeError, match=r"2 episodes attempted \(max_attempts=2\).*keep='success'"):
        record_tiny(root, keep="success", max_attempts=2)
    shard = root.with_name("hopeless.partial") / "shard-00"
    assert read_progress(shard)["extra"] == {"attempts": 2, "discarded": 2}
    with pytest.raises(RuntimeError, match="4 episodes attempted"):  # resumed: seeds 2, 3, not 0, 1 again
        record_tiny(root, keep="success", max_attempts=4, resume=True)
    assert not root.exists()


@pytest.mark.slow
def test_one_shard_is_moved_into_place_not_copied(tmp_path, record_tiny, monkeypatch):
    import lcla_data.shards

    monkeypatch.setattr(lcla_data.shards, "merge_shards", lambda *a, **k: pytest.fail("one shard was merged"))
    root = record_tiny(tmp_path / "moved", num_frames=40)
    info = json.loads((root / "meta" / "info.json").read_text())
    assert (info["total_episodes"], info["total_frames"]) == (2, 40)
    assert (info["data_files_size_in_mb"], info["video_files_size_in_mb"]) == (100, 200)  # LeRobot's defaults again
    assert len(list((root / "data").rglob("*.parquet"))) == 2  # the shard's files, one per episode
    assert len(list((root / "meta" / "episodes").rglob("*.parquet"))) == 1
    assert not root.with_name("moved.partial").exists()


def test_a_run_stopped_after_the_last_frame_resumes_without_recording_again(tmp_path, record_tiny, monkeypatch):
    import recorders.record
    from lcla_data.dataset import open_dataset

    def killed(shard):
        raise KeyboardInterrupt  # stands for a kill while the finished shard is published

    root = tmp_path / "stopped"
    with monkeypatch.context() as patch:
        patch.setattr(recorders.record, "publish_one_shard", killed)
        with pytest.raises(KeyboardInterrupt):
            record_tiny(root, num_frames=40)
    work = root.with_name("stopped.partial")
    assert not root.exists() and (work / "recorded.json").is_file()
    monkeypatch.setattr(recorders.record, "_run_shards", lambda *a: pytest.fail("the episodes were recorded again"))
    record_tiny(root, num_frames=40, resume=True)
    ds = open_dataset(root)
    assert ds.num_episodes == 2 and len(ds) == 40
    assert not work.exists()


def test_publishing_a_shard_finishes_an_episodes_swap_stopped_between_its_renames(tmp_path, tiny_shard):
    import shutil

    from lcla_data.integrity import episodes_files, pointer_problems
    from lcla_data.shards import publish_one_shard

    shard = tiny_shard  # read-only: every case below publishes a copy
    packed = publish_one_shard(Path(shutil.copytree(shard, tmp_path / "packed")))
    assert [(c, f) for _, c, f in episodes_files(packed)] == [(0, 0)] and pointer_problems(packed) == []

    stopped = Path(shutil.copytree(shard, tmp_path / "stopped"))  # stopped after `live -> .old`, before `.new -> live`
    (stopped / "meta" / "episodes").rename(stopped / "meta" / "episodes.old")
    shutil.copytree(packed / "meta" / "episodes", stopped / "meta" / "episodes.new")
    publish_one_shard(stopped)
    assert sorted(p.name for p in (stopped / "meta").iterdir() if p.name.startswith("episodes")) == ["episodes"]
    assert [(c, f) for _, c, f in episodes_files(stopped)] == [(0, 0)] and pointer_problems(stopped) == []

    writing = Path(shutil.copytree(shard, tmp_path / "writing"))  # stopped while writing `.new`
    (writing / "meta" / "episodes.new" / "chunk-000").mkdir(parents=True)
    (writing / "meta" / "episodes.new" / "chunk-000" / "file-000.parquet").write_bytes(b"PAR1 truncated")
    publish_one_shard(writing)
    assert [(c, f) for _, c, f in episodes_files(writing)] == [(0, 0)] and pointer_problems(writing) == []


@pytest.mark.slow
def test_a_kept_episode_rendered_by_its_replay_equals_one_rendered_pass(tmp_path, tiny_record_config):
    """keep=success plays an episode without the camera and renders only a successful one, by replaying its
    executed actions (exploration noise included): every array equals what one rendered pass records."""
    from dataclasses import replace

    from recorders.rollout import Roller
    from recorders.sim import EnvConfig

    base = tiny_record_config(
        tmp_path / "unused",
        random_expert_seed=None,
        stochastic=True,
        depth=True,
        env=EnvConfig(image_size=(64, 64), start="random", episode_seconds=6.0, start_max_path_fraction=None),
    )  # starts too far for 6 s: time-outs
    two_pass, one_pass = (Roller(replace(base, keep=keep).resolved(), 0) for keep in ("success", "all"))
    success = schema.OUTCOMES.index("success")
    episodes = [two_pass.episode(attempt) for attempt in range(6)]
    kept = [e for e in episodes if e.outcome == success]
    failed = [e for e in episodes if e.outcome != success]
    assert kept and failed  # capped at 6 s, the default expert reaches the nearer goals and times out on the rest
    assert schema.image_key() not in failed[0].frames  # a discarded episode is never rendered
    reference = one_pass.episode(kept[0].attempt)
    assert sorted(kept[0].frames) == sorted(reference.frames)
    for key, value in reference.frames.items():
        np.testing.assert_array_equal(kept[0].frames[key], value, err_msg=key)
    two_pass.close()
    one_pass.close()
