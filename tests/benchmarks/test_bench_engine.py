"""Engine scaling benchmark: the unit a cluster scales by, a worker pinned to one core (``--executor.pin true``: its
process on one free core, torch, BLAS, OpenMP and llvmpipe at one thread each): the same two tasks on 1 pinned
worker (one after the other) and on 2 (at once), through the same code path. Recording: frames/s over the tasks' own
window (first task's start to the last one's end). Evaluation (episodes/s), at two sizes, so that the slope of wall
time over episodes (what a further episode costs: the rate a cluster's tasks add up to) and the intercept (process
start, each task's start-up, the merge: paid once per run) are measured apart; and the default on one machine
(``lcla-record`` with one shard through the engine's local executor) against the same recording without the engine
(``record_shard`` and ``publish_one_shard`` called directly: the path before the engine).

Why pinned: on two cores, two unpinned shard workers recorded at 0.75x the frames/s of one (55.5 vs 74.5 on a
quiet AMD EPYC machine): one worker's llvmpipe and torch already spread over both cores. Targets (issue 24):
2 pinned workers >= 1.7x one pinned worker for both; the default >= 0.9x the engine-free path (no slower, to
machine noise). Every measurement runs in its own process (a pinned process stays pinned), interleaved over
``REPEATS``; medians are quoted. Each run also gives the per-task start-up and the publish/merge time, from which
the table projects a 64-core node (info rows: start-up and publish do not shrink with more workers).

Needs 2 quiet cores; on a loaded machine the ratios measure the load. A smoke run (tiny sizes, numbers
meaningless): ``LCLA_BENCH_ENGINE_SMOKE=1``.

    MUJOCO_GL=egl HF_HUB_OFFLINE=1 python -m pytest -q -s tests/benchmarks/test_bench_engine.py
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from lcla_data.schema import FPS

REPO = Path(__file__).resolve().parents[2]
SMOKE = os.environ.get("LCLA_BENCH_ENGINE_SMOKE") == "1"
EPISODE_FRAMES = 20 if SMOKE else 150  # the random expert's episodes run to the time limit: fixed lengths
FRAMES_PER_WORKER = 40 if SMOKE else 900
SIZE = 64 if SMOKE else 224
EVAL_GOALS = 2 if SMOKE else 18  # Room A's goals, dealt round robin over the tasks
EVAL_PER_GOAL = (1, 2) if SMOKE else (2, 12)  # episodes per goal of the small and the large evaluation
EVAL_STEPS = 20 if SMOKE else 150
REPEATS = 1 if SMOKE else 3
PAPER_FRAMES = 52_000
CORES = 64


def _run(args: list[str]) -> float:
    """Run ``args`` as a subprocess; its wall seconds."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1"}
    t0 = time.perf_counter()
    out = subprocess.run(args, cwd=REPO, env=env, capture_output=True, text=True, timeout=3600)
    assert out.returncode == 0, out.stderr[-3000:]
    return time.perf_counter() - t0


def _record(root: Path, shards: int, workers: int, pin: bool) -> dict[str, float]:
    """``lcla-record`` of ``shards`` shards of ``FRAMES_PER_WORKER`` frames on ``workers`` workers: frames/s of the
    recording (first task's start to the last one's end) and of the whole command, and the seconds outside the
    recording (process start, expert check, publish)."""
    frames = shards * FRAMES_PER_WORKER
    executor = [f"--executor.workers={workers}"] if shards > 1 else []
    wall = _run(
        [
            sys.executable,
            "-m",
            "recorders.record",
            f"--root={root}",
            "--random_expert_seed=0",
            "--keep=all",
            f"--env.image_size=[{SIZE},{SIZE}]",
            f"--env.episode_seconds={EPISODE_FRAMES / FPS}",
            "--env.start_max_path_fraction=null",
            f"--num_frames={frames}",
            f"--num_workers={shards}",
            "--progress=false",
            f"--executor.pin={str(pin).lower()}",
            *executor,
        ]
    )
    recording = json.loads((root / "meta" / "lcla_room.json").read_text())["recording"]
    return {
        "frames_per_s": frames / recording["wall_seconds"],
        "end_to_end": frames / wall,
        "outside_s": wall - recording["wall_seconds"],
    }


ENGINE_FREE = """
import sys, time
from dataclasses import replace
from pathlib import Path
from lcla_data.dataset import write_meta
from recorders.record import (PublishRecording, RecordConfig, _expert_meta, partial_dir, record_shard,
                              shard_root)
from recorders.sim import EnvConfig
root, frames, size, seconds = Path(sys.argv[1]).resolve(), int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
cfg = RecordConfig(root=root, num_frames=frames, random_expert_seed=0, keep="all", progress=False,
                   env=EnvConfig(image_size=(size, size), episode_seconds=seconds, start="random",
                                 start_max_path_fraction=None)).resolved()
expert = _expert_meta(cfg)
work = partial_dir(root)
started = time.time()
result = record_shard(cfg, 0, shard_root(work, 0), frames)
write_meta(work, "tasks/shard-00.json", {**result, "started": started, "ended": time.time()})
PublishRecording(cfg, expert)()
"""


def _record_engine_free(root: Path) -> float:
    """End-to-end frames/s of one shard recorded and published without the engine: ``lcla-record``'s one-shard path
    (expert check, ``record_shard``, ``PublishRecording``) called directly, as it ran before the engine (today's
    best single process: the pipelined producer where there are 2 cores, as the default resolves it)."""
    wall = _run(
        [sys.executable, "-c", ENGINE_FREE, str(root), str(FRAMES_PER_WORKER), str(SIZE), str(EPISODE_FRAMES / FPS)]
    )
    return FRAMES_PER_WORKER / wall


def _eval(out: Path, tasks: int, workers: int, per_goal: int, pin: bool = True) -> dict[str, float]:
    """``lcla-eval`` of the expert on ``EVAL_GOALS`` goals x ``per_goal`` episodes (room_a, the paper protocol) as
    ``tasks`` engine tasks on ``workers`` pinned workers (``pin=False``: the one-process default, 2 env threads):
    episodes/s and wall seconds of the whole command (process start, task start-up and the merge included)."""
    executor = [f"--executor.tasks={tasks}", f"--executor.workers={workers}", "--executor.pin=true"] if pin else []
    wall = _run(
        [
            sys.executable,
            "-m",
            "models.eval.evaluate",
            "--policies=[expert]",
            "--rooms=[room_a]",
            f"--max_goals={EVAL_GOALS}",
            f"--episodes_per_goal={per_goal}",
            f"--output_dir={out}",
            f"--env.episode_seconds={EVAL_STEPS / FPS}",
            "--progress=false",
            *executor,
        ]
    )
    return {"episodes_per_s": EVAL_GOALS * per_goal / wall, "wall_s": wall}


def _marginal(small: list[dict[str, float]], large: list[dict[str, float]]) -> tuple[float, float]:
    """(episodes/s, fixed seconds) of a configuration from its runs at two sizes: the slope of wall time over
    episodes (what each further episode costs) and the intercept (process start, task start-up, merge), medians
    over the repeats."""
    extra = EVAL_GOALS * (EVAL_PER_GOAL[1] - EVAL_PER_GOAL[0])
    slope = statistics.median((b["wall_s"] - a["wall_s"]) / extra for a, b in zip(small, large, strict=True))
    fixed = statistics.median(a["wall_s"] for a in small) - slope * EVAL_GOALS * EVAL_PER_GOAL[0]
    return 1.0 / slope, fixed


def test_pinned_workers_scale_recording_and_evaluation(tmp_path, bench):
    runs: dict[str, list[dict[str, float]]] = {
        k: []
        for k in ("rec1", "rec2", "default", "free", "ev1_small", "ev1_large", "ev2_small", "ev2_large", "ev_default")
    }
    for i in range(REPEATS):  # interleaved: slow drifts of the machine's load hit every configuration alike
        # the same 2 shards on 1 pinned worker (one after the other) and on 2 (at once): the same code path, so the
        # ratio is the engine's scaling alone (a one-shard run records in the driver, a path of its own)
        runs["rec1"].append(_record(tmp_path / f"rec1_{i}", 2, 1, pin=True))
        runs["rec2"].append(_record(tmp_path / f"rec2_{i}", 2, 2, pin=True))
        runs["default"].append(_record(tmp_path / f"default_{i}", 1, 1, pin=False))
        runs["free"].append({"end_to_end": _record_engine_free(tmp_path / f"free_{i}")})
        for size, per_goal in zip(("small", "large"), EVAL_PER_GOAL, strict=True):
            # the same 2 tasks on 1 pinned worker (one after the other) and on 2 (at once)
            runs[f"ev1_{size}"].append(_eval(tmp_path / f"ev1_{size}_{i}", 2, 1, per_goal))
            runs[f"ev2_{size}"].append(_eval(tmp_path / f"ev2_{size}_{i}", 2, 2, per_goal))
        runs["ev_default"].append(_eval(tmp_path / f"ev_default_{i}", 1, 1, EVAL_PER_GOAL[1], pin=False))

    def median(key: str, field: str) -> float:
        return statistics.median(r[field] for r in runs[key])

    rec1, rec2 = median("rec1", "frames_per_s"), median("rec2", "frames_per_s")
    (ev1, fixed1), (ev2, fixed2) = (
        _marginal(runs["ev1_small"], runs["ev1_large"]),
        _marginal(runs["ev2_small"], runs["ev2_large"]),
    )
    bench.row(
        "record, 2 shards on 2 pinned workers",
        rec2,
        "frames/s",
        baseline=rec1,
        baseline_name="the same 2 shards on 1 pinned worker",
        min_ratio=1.7,
    )
    bench.row(
        "eval (expert), 2 tasks on 2 pinned workers, marginal",
        ev2,
        "episodes/s",
        baseline=ev1,
        baseline_name="the same 2 tasks on 1 pinned worker",
        min_ratio=1.7,
    )
    bench.row(
        "eval, 2 tasks on 2 pinned workers, end to end",
        median("ev2_large", "episodes_per_s"),
        "episodes/s",
        baseline=median("ev1_large", "episodes_per_s"),
        baseline_name="on 1 pinned worker",
    )
    bench.row(
        "record default (engine, local, 1 shard), end to end",
        median("default", "end_to_end"),
        "frames/s",
        baseline=median("free", "end_to_end"),
        baseline_name="same shard without the engine",
        min_ratio=0.9,
    )
    bench.row(
        "eval, 2 tasks on 2 pinned workers vs the one-process default, end to end",
        median("ev2_large", "episodes_per_s"),
        "episodes/s",
        baseline=median("ev_default", "episodes_per_s"),
        baseline_name="one process, 2 env threads",
    )

    # 64 cores: each worker records at rec1 (x the 2-worker efficiency, at most 1); what a run pays outside the
    # recording (process start, the pool's start-up, each worker's imports: in parallel; the publish) is taken as the
    # 2-worker run's. The publish renames each episode's files and rewrites the later shards' data files, so it grows
    # with the episodes: the projection is a lower bound on the time, measured at 2 shards only.
    efficiency = rec2 / (2 * rec1)
    outside_s = median("default", "outside_s")  # one shard in this process
    outside_pool = median("rec2", "outside_s")  # 2 shards on a pool of 2
    one = PAPER_FRAMES / rec1 + outside_s
    many = PAPER_FRAMES / (CORES * rec1 * min(1.0, efficiency)) + outside_pool
    bench.row(f"paper recording ({PAPER_FRAMES} frames) on 1 pinned worker, projected", one, "s")
    bench.row(
        f"paper recording on {CORES} pinned workers, projected",
        many,
        "s",
        baseline=one,
        baseline_name="1 pinned worker",
        target=f"speed-up {one / many:.1f}x of {CORES}",
    )
    bench.note(
        f"per run outside the recording (process start, expert check, task start-up, publish): "
        f"{outside_s:.1f} s with 1 shard, {median('rec2', 'outside_s'):.1f} s with 2 shards on 2 workers, "
        f"{median('rec1', 'outside_s'):.1f} s on 1; 2-worker efficiency "
        f"{efficiency:.2f}; eval: fixed cost per run (process start, task start-up, merge; the intercept of wall "
        f"over episodes) {fixed1:.1f} s on 1 worker, {fixed2:.1f} s on 2, episodes per run "
        f"{EVAL_GOALS * EVAL_PER_GOAL[0]} and {EVAL_GOALS * EVAL_PER_GOAL[1]}"
    )
    bench.note(
        f"{SIZE}x{SIZE}, {EPISODE_FRAMES}-frame episodes, {FRAMES_PER_WORKER} frames per worker, "
        f"{REPEATS} repeats, load average {os.getloadavg()[0]:.1f} at the end" + (" (SMOKE)" if SMOKE else "")
    )
    bench.finish()
