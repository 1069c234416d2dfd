"""The engine's local executor (``lcla_data.engine``, datatrove's ``LocalPipelineExecutor``) on trivial tasks: a pool
worker SIGKILLed mid-task stops the run with one line naming its rank (datatrove's pool alone would wait for it
forever), the next invocation runs only that rank; a pinned task holds one core of its own."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from lcla_data.cli import CommandError
from lcla_data.engine import ExecutorConfig, Stage, engine_dir, local_workers, run_stage

REPO = Path(__file__).resolve().parents[2]


@dataclass
class _Task:
    """Appends its pid to ``<out>/<rank>.runs``; rank 1 then sleeps when ``hang`` (the task to kill)."""

    out: str
    hang: bool

    def __call__(self, rank: int, world_size: int) -> None:
        with open(Path(self.out) / f"{rank}.runs", "a") as f:
            f.write(f"{os.getpid()}\n")
        if self.hang and rank == 1:
            time.sleep(600)


def _runs(out: Path, rank: int) -> list[int]:
    path = out / f"{rank}.runs"
    return [int(p) for p in path.read_text().split()] if path.is_file() else []


def test_a_killed_pool_worker_stops_the_run_and_the_next_invocation_runs_only_its_task(tmp_path):
    logs, executor = tmp_path / "engine", ExecutorConfig(workers=2)

    def kill_rank_1() -> None:
        deadline = time.time() + 600
        while not _runs(tmp_path, 1) and time.time() < deadline:
            time.sleep(0.05)
        os.kill(_runs(tmp_path, 1)[0], signal.SIGKILL)

    killer = threading.Thread(target=kill_rank_1, daemon=True)
    killer.start()
    with pytest.raises(CommandError, match=r"task\(s\) \[1\] died mid-task .* --resume true"):
        run_stage(Stage("demo", _Task(str(tmp_path), hang=True), 2, finish=lambda: "published"), executor, logs, "demo")
    killer.join()
    assert (logs / "completions" / "00000").is_file() and not (logs / "completions" / "00001").exists()
    worker = _runs(tmp_path, 1)[0]
    assert worker != os.getpid()

    result = run_stage(
        Stage("demo", _Task(str(tmp_path), hang=False), 2, finish=lambda: "published"), executor, logs, "demo"
    )
    assert result.value == "published" and not result.submitted
    assert len(_runs(tmp_path, 0)) == 1 and len(_runs(tmp_path, 1)) == 2  # rank 0 skipped, rank 1 run again


def test_one_task_runs_in_this_process_and_the_defaults_follow_the_machine(tmp_path):
    result = run_stage(
        Stage("demo", _Task(str(tmp_path), hang=False), 1, finish=lambda: 7),
        ExecutorConfig(),
        tmp_path / "engine",
        "demo",
    )
    assert result.value == 7 and _runs(tmp_path, 0) == [os.getpid()]
    assert local_workers(ExecutorConfig(), 64) == os.cpu_count() and local_workers(ExecutorConfig(workers=8), 3) == 3
    work, target = tmp_path / "x.partial", tmp_path / "x"
    assert engine_dir(ExecutorConfig(), work, target) == (work / "engine").resolve()
    assert engine_dir(ExecutorConfig(type="slurm"), work, target) == (tmp_path / "x.engine").resolve()


PIN = """
import os, sys
from lcla_data.engine_step import pin_to_one_core
core = pin_to_one_core()
import torch
print(core, sorted(os.sched_getaffinity(0)), torch.get_num_threads(), os.environ["LP_NUM_THREADS"], flush=True)
sys.stdin.read()  # hold the core until the test closes stdin
"""


@pytest.mark.slow
@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="needs two cores")
def test_pinned_tasks_each_hold_a_core_of_their_own(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(REPO), "LCLA_CORE_LOCKS": str(tmp_path / "locks")}
    procs, lines = [], []
    try:
        for _ in range(2):
            procs.append(
                subprocess.Popen(
                    [sys.executable, "-c", PIN], env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
                )
            )
            lines.append(procs[-1].stdout.readline().split(" ", 1))
    finally:
        for p in procs:
            p.communicate(timeout=120)
    cores = [int(core) for core, _ in lines]
    assert len(set(cores)) == 2
    for core, rest in lines:
        assert rest.strip() == f"[{core}] 1 1"  # affinity: that core only; torch and llvmpipe at one thread
