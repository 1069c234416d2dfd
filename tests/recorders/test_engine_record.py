"""``lcla-record`` on the engine (``lcla_data.engine``: datatrove's executors): a shard whose worker is SIGKILLed
mid-task is rerun by the next invocation, from its last committed episode, while the finished shard is skipped;
the published dataset holds every episode exactly once, passes ``lcla-dataset check`` and its latents are the
expert's. Real processes throughout: the CLI, datatrove's ``LocalPipelineExecutor`` with two workers, a kill."""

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

REPO = Path(__file__).resolve().parents[2]
EPISODE_FRAMES = 20
FRAMES = 200  # two shards of five 20-frame episodes
ENV = {**os.environ, "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1"}

pytestmark = [pytest.mark.slow, pytest.mark.e2e]


def _record_cli(root: Path, *extra: str) -> list[str]:
    args = [
        f"--root={root}",
        "--random_expert_seed=0",
        "--keep=all",
        "--env.image_size=[64,64]",
        f"--env.episode_seconds={EPISODE_FRAMES / schema.FPS}",
        "--env.start_max_path_fraction=null",
        f"--num_frames={FRAMES}",
        "--num_workers=2",
        "--progress=false",
        "--pipeline=false",
    ]
    return [sys.executable, "-m", "recorders.record", *args, *extra]


def _columns(root: Path) -> dict[str, np.ndarray]:
    import pyarrow.parquet as pq

    table = pq.read_table(sorted((root / "data").rglob("*.parquet")))
    return {name: np.stack(table.column(name).to_numpy(zero_copy_only=False)) for name in table.column_names}


def _wait_for(condition, seconds: float, what: str) -> None:
    deadline = time.time() + seconds
    while time.time() < deadline:
        if condition():
            return
        time.sleep(0.02)
    pytest.fail(f"{what} within {seconds:.0f} s")


def test_a_shard_whose_worker_is_killed_is_rerun_by_the_next_invocation_and_the_other_skipped(tmp_path):
    from lcla_data.dataset import open_dataset
    from lcla_data.shards import read_progress
    from recorders.expert import FrozenExpert

    root = tmp_path / "killed"
    work = tmp_path / "killed.partial"
    engine, shard = work / "engine", work / "shard-01"
    proc = subprocess.Popen(
        _record_cli(root), env=ENV, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    try:
        _wait_for(
            lambda: (
                (engine / "pids" / "00001").is_file()
                and shard.exists()
                and (read_progress(shard) or {}).get("episodes", 0) >= 2
            ),
            1800,
            "shard 1 committed no 2 episodes",
        )
        worker = int((engine / "pids" / "00001").read_text())
        assert worker != proc.pid  # a pool worker, not the driver
        os.kill(worker, signal.SIGKILL)
        _, stderr = proc.communicate(timeout=1200)  # the driver notices, lets shard 0 finish and stops
    finally:
        proc.kill()
    committed = read_progress(shard)["episodes"]
    assert 2 <= committed < FRAMES // 2 // EPISODE_FRAMES, "the kill landed after the shard's last episode"
    assert proc.returncode == 1, stderr[-3000:]
    assert "lcla-record: error: record: the worker(s) of task(s) [1] died mid-task" in stderr
    assert (engine / "completions" / "00000").is_file() and not (engine / "completions" / "00001").exists()
    assert not root.exists()
    shard0 = (work / "shard-00.state" / "progress.json").read_text()

    out = subprocess.run(
        _record_cli(root, "--resume=true"), env=ENV, cwd=REPO, capture_output=True, text=True, timeout=1800
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert "record: 1 of 2 task(s) completed by an earlier invocation, skipped: [0]" in out.stderr
    episodes = FRAMES // EPISODE_FRAMES
    assert f"wrote {root}: {episodes} episodes, {FRAMES} frames" in out.stderr
    shards = json.loads((root / schema.ROOM_META).read_text())["recording"]["shards"]
    assert json.loads(shard0)["extra"]["attempts"] == shards[0]["attempts"] == 5  # shard 0 recorded once
    assert shards[1]["attempts"] == 5  # shard 1: its committed episodes kept, the partial one recorded again

    check = subprocess.run(
        [sys.executable, "-m", "lcla_data.integrity", "check", f"--root={root}"],
        env=ENV,
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert check.returncode == 0, check.stderr[-2000:]
    ds = open_dataset(root)
    assert ds.num_episodes == episodes and len(ds) == FRAMES
    cols = _columns(root)
    assert np.array_equal(cols["index"], np.arange(FRAMES))
    seeds = [int(cols[schema.EPISODE_SEED][cols["episode_index"] == e][0]) for e in range(episodes)]
    assert sorted(seeds) == list(range(episodes))  # each episode exactly once: none lost, none twice
    assert all((cols["episode_index"] == e).sum() == EPISODE_FRAMES for e in range(episodes))
    expert = FrozenExpert.random(seed=0)
    states = cols[schema.STATE].astype(np.float32)
    for dim in schema.LATENT_DIMS:
        np.testing.assert_allclose(cols[schema.latent_key(dim)], expert.encode(states, dim), atol=1e-5)
    assert not work.exists()
