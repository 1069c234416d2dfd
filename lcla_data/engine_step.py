"""The datatrove ``PipelineStep`` every lcla stage runs as (``lcla_data.engine``): one task of a stage, given
its rank and the world size, on whichever executor (local, Slurm, Ray) schedules it.

Kept apart from ``engine`` because it imports datatrove at its top (0.1-2 s): only a command that runs a
stage imports it, so ``--help`` stays fast.
"""

from __future__ import annotations

import fcntl
import logging
import os
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from datatrove.pipeline.base import PipelineStep
from loguru import logger as datatrove_logger

from .cli import LOG_LEVEL_ENV, configure_logging

logger = logging.getLogger(__name__)

QUIET_ENV = "LCLA_QUIET_DATATROVE"  # set by the local driver: its pool workers inherit it


def quiet_datatrove() -> None:
    """datatrove logs through loguru to stderr (each task's start, its pipeline, a stats table): on this machine
    lcla's own lines and progress bars say what a run does, so the local executor turns datatrove's off, in the
    driver and (``QUIET_ENV``) in its pool workers; ``LCLA_LOG_LEVEL=DEBUG`` keeps them. Cluster tasks keep them
    (their job logs)."""
    if os.environ.get(LOG_LEVEL_ENV, "INFO").upper() != "DEBUG":
        datatrove_logger.disable("datatrove")


if os.environ.get(QUIET_ENV) == "1":  # this module is imported in each pool worker before its task's first line
    quiet_datatrove()

PIDS_DIR = "pids"  # <logging_dir>/pids/<rank>: the pid of the process running that task
CORE_LOCKS_ENV = "LCLA_CORE_LOCKS"  # where the per-core lock files live (one directory per machine)
CORE_LOCKS = Path(
    os.environ.get(CORE_LOCKS_ENV)
    or Path("/dev/shm" if os.path.isdir("/dev/shm") else tempfile.gettempdir()) / "lcla-cores"
)
SINGLE_THREAD_ENV = (
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "LP_NUM_THREADS",
)  # LP_: Mesa llvmpipe's render threads, read when a GL context is made
_held_locks: list[int] = []  # the lock of the core this process holds, open for its lifetime


def pin_to_one_core() -> int | None:
    """Pin this process (every thread it has, and those it starts) to one core no other pinned lcla task on this
    machine holds, and set torch, BLAS, OpenMP and llvmpipe to one thread. A core is claimed with an exclusive
    ``flock`` on ``CORE_LOCKS/core-<n>.lock``, released by the kernel when the process ends, however it ends.
    Returns the core, or None when every allowed core is taken (then only the thread counts are set)."""
    for name in SINGLE_THREAD_ENV:
        os.environ[name] = "1"
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(1)
    threadpool_limits(1)
    if _held_locks:
        return next(iter(os.sched_getaffinity(0)))
    CORE_LOCKS.mkdir(parents=True, exist_ok=True)
    for core in sorted(os.sched_getaffinity(0)):
        fd = os.open(CORE_LOCKS / f"core-{core}.lock", os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            continue
        _held_locks.append(fd)
        for tid in os.listdir("/proc/self/task"):  # sched_setaffinity(pid) sets one thread; set them all
            try:
                os.sched_setaffinity(int(tid), {core})
            except OSError:  # a thread that ended meanwhile
                pass
        return core
    logger.warning(
        "pin: every core of %s is held by another pinned task; running unpinned (one thread each)",
        sorted(os.sched_getaffinity(0)),
    )
    return None


def watch_driver(driver_pid: int, interval_s: float = 0.5) -> None:
    """In a local pool worker: exit as soon as the driver that started the run is gone (SIGKILLed), so no orphan
    keeps writing into files the next invocation resumes. The worker's parent is datatrove's forkserver, which
    exits with the driver: a changed parent or a missing driver both mean the run is over."""
    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(interval_s)
            try:
                os.kill(driver_pid, 0)
            except ProcessLookupError:
                os._exit(1)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, daemon=True, name="lcla-watch-driver").start()


class LclaStep(PipelineStep):
    """Runs ``task(rank, world_size)``: one unit of an lcla stage (a shard of episodes, a range of frames, a
    group of evaluation jobs). ``task`` must be picklable (dill) and safe to run again after a kill: datatrove
    reruns every rank without a completion file, and the lcla tasks resume from what they committed.

    Before the task: its pid goes to ``<logging_dir>/pids/<rank>`` (the local driver's watchdog finds a task
    whose worker was killed by it), ``pin`` pins the process to one free core with one thread per library, and
    ``driver_pid`` (local executor, a pool worker) makes the task exit when the driver is gone."""

    name = "lcla task"
    type = "lcla"

    def __init__(
        self,
        task: Callable[[int, int], Any],
        label: str,
        logging_dir: str | None = None,
        pin: bool = False,
        driver_pid: int | None = None,
    ):
        self.name = label  # before PipelineStep's __init__: its stats are named after the step
        super().__init__()
        self.task = task
        self.logging_dir, self.pin, self.driver_pid = logging_dir, pin, driver_pid

    def run(self, data: Any = None, rank: int = 0, world_size: int = 1) -> None:
        if not logging.getLogger("lcla_data").handlers:  # a cluster task (launch_pickled_pipeline, a Ray actor)
            configure_logging()
        if self.logging_dir is not None:
            pids = Path(self.logging_dir) / PIDS_DIR
            pids.mkdir(parents=True, exist_ok=True)
            (pids / f"{rank:05d}").write_text(str(os.getpid()))
        if self.driver_pid is not None and self.driver_pid != os.getpid():
            watch_driver(self.driver_pid)
        if self.pin:
            core = pin_to_one_core()
            logger.info("task %d/%d pinned to core %s", rank, world_size, core)
        with self.track_time("task"):
            self.task(rank, world_size)
        self.stat_update("tasks")
