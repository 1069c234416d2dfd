"""Where ``lcla-record``, ``lcla-augment`` and ``lcla-eval`` run their work: datatrove's pipeline executors.

A command cuts its work into a ``Stage``: ``tasks`` units (a shard of episodes, a range of frames, a group of
(room, goal, seed) evaluation jobs), each ``task(rank, world_size)``, and a ``finish()`` that publishes them
as one result (one LeRobot dataset, one ``results.json``) once every task is complete. ``run_stage`` hands
the tasks to the executor ``--executor.type`` names, each wrapped in a datatrove ``PipelineStep``
(``lcla_data.engine_step.LclaStep``):

* ``local`` (the default): datatrove's ``LocalPipelineExecutor`` on this machine, ``workers`` tasks at a time
  (1: in this process, as lcla always ran one shard; more: a forkserver pool). Then ``finish`` here.
* ``slurm``: ``SlurmPipelineExecutor``, one job array of ``tasks`` (``sbatch``), and a one-task job after it
  (``afterok``) that runs ``finish``. The command returns once both are submitted.
* ``ray``: ``RayPipelineExecutor`` on the cluster at ``ray.address``; ``finish`` here once every task is done.

Faults: datatrove writes ``<logging_dir>/completions/<rank>`` when a task ends, and a later invocation
(``--resume true``) runs only the ranks without one; each lcla task resumes from what it had committed
(``ShardWriter``'s commits, ``episodes.jsonl`` lines), so nothing written is lost or done twice. On the local
executor a worker killed mid-task (SIGKILL, the OOM killer) would leave datatrove's pool waiting for it
forever: a watchdog thread here sees its pid gone without a completion, lets the other tasks end, and stops
the run with one line naming the lost ranks. ``--executor.dry_run true`` writes the Slurm job scripts or
the Ray task spec and submits nothing.

This module imports nothing heavy; datatrove is imported when a stage runs.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shlex
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from .cli import CommandError

logger = logging.getLogger(__name__)

ExecutorType = Literal["local", "slurm", "ray"]
WATCH_INTERVAL_S = 0.5  # how often the local driver polls progress and its workers


@dataclass
class SlurmConfig:
    """``--executor.slurm.*``: how the job array is submitted (``sbatch``)."""

    partition: str = "cpu"  # the partition the tasks run in
    time: str = "04:00:00"  # wall-clock limit of one task (HH:MM:SS)
    qos: str = ""  # quality of service (empty: the partition's default)
    job_name: str | None = None  # None: lcla-<command>
    venv_path: str | None = None  # a venv's bin/activate sourced by the job (None: this interpreter's, if any)
    env_command: str | None = None  # a shell line run before the task instead (e.g. "module load ...; conda ...")
    sbatch_args: dict[str, str] = field(default_factory=dict)  # more #SBATCH lines, e.g. {"account": "lab"}
    max_array_size: int = 1001  # the cluster's MaxArraySize; more tasks are submitted as several arrays


@dataclass
class RayConfig:
    """``--executor.ray.*``: the Ray cluster and each task's resources."""

    address: str | None = "auto"  # ray.init(address): "auto" (this node's cluster), "ray://head:10001", None: local
    gpus_per_task: float = 0  # GPUs reserved per task (evaluation with a policy on a GPU)
    resources: dict[str, float] = field(default_factory=dict)  # custom Ray resources per task
    time_s: int | None = None  # a task running longer is killed and resubmitted (None: no limit)


@dataclass
class ExecutorConfig:
    """``--executor.*``: which datatrove executor runs a command's tasks. Most often changed: ``type``, ``tasks``,
    ``workers``, ``pin``, ``slurm.partition``, ``ray.address``."""

    type: ExecutorType = "local"  # local (this machine), slurm (a job array), ray (tasks on a Ray cluster)
    tasks: int | None = None  # units of work (None: the command's default; lcla-record: --num_workers shards)
    workers: int | None = None  # tasks at once (None: local min(tasks, cores); slurm and ray: no limit)
    pin: bool = False  # each task on one core of its own, torch/BLAS/OpenMP/llvmpipe at one thread
    cpus_per_task: int = 1  # cores reserved per task (slurm, ray)
    mem_per_cpu_gb: int = 4  # memory reserved per core, GB (slurm, ray; a recording task peaks near 1.5 GB)
    logging_dir: Path | None = None  # datatrove's logs, stats and completion files (None: in the run's work dir)
    dry_run: bool = False  # slurm, ray: write the job scripts / task spec under logging_dir and submit nothing
    slurm: SlurmConfig = field(default_factory=SlurmConfig)
    ray: RayConfig = field(default_factory=RayConfig)

    def validate(self, prefix: str = "executor.") -> None:
        if self.tasks is not None and self.tasks < 1:
            raise ValueError(f"{prefix}tasks: expected >= 1, found {self.tasks}")
        if self.workers is not None and self.workers < 1:
            raise ValueError(f"{prefix}workers: expected >= 1, found {self.workers}")
        if self.cpus_per_task < 1 or self.mem_per_cpu_gb < 1:
            raise ValueError(
                f"{prefix}cpus_per_task and mem_per_cpu_gb: expected >= 1, found {self.cpus_per_task} "
                f"and {self.mem_per_cpu_gb}"
            )
        if self.dry_run and self.type == "local":
            raise ValueError(f"{prefix}dry_run: writes a cluster's job scripts; expected --executor.type slurm or ray")

    @property
    def distributed(self) -> bool:
        """Whether the tasks run in other processes than this one (a pool, a cluster)."""
        return self.type != "local" or (self.workers or 1) > 1


@dataclass
class Stage:
    """What a command hands the engine. ``task(rank, world_size)`` and ``finish()`` must be picklable (they travel to
    pool workers and cluster nodes) and safe to run again after a kill."""

    name: str  # "record", "augment", "eval": in job names and log lines
    task: Callable[[int, int], Any]
    tasks: int
    finish: Callable[[], Any]
    progress: Callable[[], None] | None = None  # polled in this process while the tasks run (a progress bar)
    preload: tuple[str, ...] = ()  # modules the local pool's forkserver imports once, shared by its workers


@dataclass
class StageResult:
    submitted: bool  # True: handed to Slurm (or written by a dry run); finish runs there, later
    value: Any = None  # finish()'s return value when it ran here
    files: list[Path] = field(default_factory=list)  # job scripts / task spec written (slurm, ray, dry runs)
    job_ids: list[str] = field(default_factory=list)


def local_workers(executor: ExecutorConfig, tasks: int) -> int:
    """Tasks at once on the local executor: ``workers``, else one per core, at most ``tasks``."""
    return min(executor.workers or os.cpu_count() or 1, tasks)


def engine_dir(executor: ExecutorConfig, work: Path, target: Path) -> Path:
    """datatrove's logging directory for a run whose work directory is ``work`` and result ``target``:
    ``--executor.logging_dir``, else ``<work>/engine`` on the local executor (removed with the work directory once
    the result is published) and ``<target>.engine`` on a cluster (kept: the jobs' logs; a new run, not a resumed
    one, empties it so no completion file of an earlier run is taken for one of its tasks)."""
    if executor.logging_dir is not None:
        return Path(executor.logging_dir).resolve()
    target = Path(target).resolve()
    return Path(work).resolve() / "engine" if executor.type == "local" else target.with_name(target.name + ".engine")


def clear_engine_dir(path: Path) -> None:
    """Remove a logging directory a new run (not a resume) would otherwise read completions from."""
    import shutil

    if Path(path).exists():
        logger.info("%s: logs of an earlier run; removed (this is a new run, not a resumed one)", path)
        shutil.rmtree(path)


def run_stage(stage: Stage, executor: ExecutorConfig, logging_dir: Path, verb: str) -> StageResult:
    """Run ``stage``'s tasks on ``executor`` (see the module doc); ``logging_dir`` holds datatrove's completion
    files, so a second call with the same one runs only the tasks a first one left."""
    executor.validate()
    logging_dir = Path(executor.logging_dir or logging_dir).resolve()
    left = incomplete_ranks(logging_dir, stage.tasks)
    if len(left) < stage.tasks:
        logger.info(
            "%s: %d of %d task(s) completed by an earlier invocation, skipped: %s",
            stage.name,
            stage.tasks - len(left),
            stage.tasks,
            sorted(set(range(stage.tasks)) - set(left)),
        )
    if executor.type == "slurm":
        return _run_slurm(stage, executor, logging_dir, verb)
    if executor.type == "ray":
        return _run_ray(stage, executor, logging_dir, verb)
    return _run_local(stage, executor, logging_dir, verb)


def _step(stage: Stage, logging_dir: Path, pin: bool, driver_pid: int | None = None, task: Any = None):
    from .engine_step import LclaStep  # lazy: datatrove

    return LclaStep(task or stage.task, f"lcla {stage.name}", str(logging_dir), pin, driver_pid)


def incomplete_ranks(logging_dir: Path, tasks: int) -> list[int]:
    done = {p.name for p in (logging_dir / "completions").glob("*")}
    return [r for r in range(tasks) if f"{r:05d}" not in done]


def _check_complete(stage: Stage, logging_dir: Path, verb: str) -> None:
    left = incomplete_ranks(logging_dir, stage.tasks)
    if left:
        raise CommandError(
            f"{stage.name}: task(s) {left} of {stage.tasks} did not complete (datatrove's logs: "
            f"{logging_dir / 'logs'}); run the same lcla-{verb} command again with --resume true: "
            "it runs only those"
        )


# ---------------------------------------------------------------------------------------------- local
class _TaskLost(Exception):
    pass


_watch_forks = False  # while a local run goes: a process forked from this one exits when this one is gone
_fork_hook = False


def _exit_with_parent_after_fork() -> None:
    """``os.register_at_fork`` hook: datatrove's local executor forks a ``multiprocess.Manager`` server from the
    driver, which would otherwise outlive a SIGKILLed driver for ever (~300 MB resident each)."""
    if not _watch_forks:
        return
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(0)

    threading.Thread(target=watch, daemon=True, name="lcla-exit-with-parent").start()


def _run_local(stage: Stage, executor: ExecutorConfig, logging_dir: Path, verb: str) -> StageResult:
    from datatrove.executor import LocalPipelineExecutor

    from .engine_step import QUIET_ENV, quiet_datatrove  # lazy: datatrove

    os.environ[QUIET_ENV] = "1"  # inherited by the pool's forkserver and workers
    quiet_datatrove()
    workers = local_workers(executor, stage.tasks)
    if workers > 1 and stage.preload:
        import multiprocess

        multiprocess.get_context("forkserver").set_forkserver_preload(list(stage.preload))
    pids = logging_dir / "pids"
    if pids.is_dir():  # pids of an earlier invocation's tasks: not ours to watch
        for p in pids.iterdir():
            p.unlink()
    run = LocalPipelineExecutor(
        pipeline=[_step(stage, logging_dir, executor.pin, os.getpid())],
        tasks=stage.tasks,
        workers=workers,
        logging_dir=str(logging_dir),
        start_method="forkserver",
    )
    global _watch_forks, _fork_hook
    if not _fork_hook:
        os.register_at_fork(after_in_child=_exit_with_parent_after_fork)
        _fork_hook = True
    watchdog = _Watchdog(stage, logging_dir, workers > 1)
    _watch_forks = True
    try:
        with watchdog:
            try:
                run.run()
            except _TaskLost:
                pass
    finally:
        _watch_forks = False
    if watchdog.lost:
        raise CommandError(
            f"{stage.name}: the worker(s) of task(s) {watchdog.lost} died mid-task (killed: SIGKILL or "
            f"the OOM killer); every other task finished. Run the same lcla-{verb} command again with "
            "--resume true: it reruns only those, from what they had committed"
        )
    _check_complete(stage, logging_dir, verb)
    return StageResult(submitted=False, value=stage.finish())


class _Watchdog:
    """While a local run goes: polls ``stage.progress`` and, with a pool (``watch_workers``), the pids the tasks
    wrote. A task whose process is gone without its completion file is lost (datatrove's pool would wait for it
    forever); once nothing else runs, the main thread is interrupted (``_TaskLost``)."""

    def __init__(self, stage: Stage, logging_dir: Path, watch_workers: bool):
        self.stage, self.logging_dir, self.watch_workers = stage, logging_dir, watch_workers
        self.lost: list[int] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._main = threading.main_thread().ident
        self._old_handler: Any = None

    def __enter__(self) -> _Watchdog:
        can_interrupt = threading.current_thread() is threading.main_thread()
        if self.watch_workers and can_interrupt:

            def raise_lost(*_: Any) -> None:
                raise _TaskLost

            self._old_handler = signal.signal(signal.SIGUSR1, raise_lost)
        self._interrupt = can_interrupt
        if self.stage.progress is not None or self.watch_workers:
            self._thread = threading.Thread(target=self._loop, daemon=True, name="lcla-engine-watchdog")
            self._thread.start()
        return self

    def __exit__(self, *_: Any) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        if self._old_handler is not None:
            signal.signal(signal.SIGUSR1, self._old_handler)
        if self.stage.progress is not None:
            with contextlib.suppress(Exception):
                self.stage.progress()

    def _loop(self) -> None:
        quiet_polls = 0
        while not self._stop.wait(WATCH_INTERVAL_S):
            if self.stage.progress is not None:
                with contextlib.suppress(Exception):  # a progress file being replaced: next poll
                    self.stage.progress()
            if not self.watch_workers:
                continue
            lost, running = self._scan()
            quiet_polls = quiet_polls + 1 if lost and not running else 0
            if quiet_polls >= 2:  # twice in a row: not a task between two others
                self.lost = lost
                logger.error("%s: task(s) %s lost their worker; stopping the run", self.stage.name, lost)
                if self._interrupt:
                    signal.pthread_kill(self._main, signal.SIGUSR1)
                return

    def _scan(self) -> tuple[list[int], list[int]]:
        done = {p.name for p in (self.logging_dir / "completions").glob("*")}
        lost, running = [], []
        for path in sorted((self.logging_dir / "pids").glob("*")):
            if path.name in done:
                continue
            try:
                pid = int(path.read_text())
                os.kill(pid, 0)
                with contextlib.suppress(OSError):  # a zombie is dead too
                    if Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] == "Z":
                        raise ProcessLookupError
                running.append(int(path.name))
            except ProcessLookupError:
                lost.append(int(path.name))
            except (ValueError, OSError):  # being written
                running.append(int(path.name))
        return lost, running


# ---------------------------------------------------------------------------------------------- slurm
@dataclass
class _Finish:
    """``finish`` as a one-task stage (the Slurm job after the array)."""

    finish: Callable[[], Any]

    def __call__(self, rank: int, world_size: int) -> None:
        self.finish()


def _venv_activate(executor: ExecutorConfig) -> str | None:
    if executor.slurm.venv_path or executor.slurm.env_command:
        return executor.slurm.venv_path
    activate = Path(sys.prefix) / "bin" / "activate"
    return str(activate) if sys.prefix != sys.base_prefix and activate.is_file() else None


def slurm_executors(stage: Stage, executor: ExecutorConfig, logging_dir: Path, verb: str) -> tuple[Any, Any]:
    """The two ``SlurmPipelineExecutor`` s of a stage: its job array and the one-task job that runs ``finish`` after
    it (``depends``: submitted with ``--dependency=afterok`` on the array)."""
    from datatrove.executor import SlurmPipelineExecutor

    s = executor.slurm
    common = {
        "time": s.time,
        "partition": s.partition,
        "cpus_per_task": executor.cpus_per_task,
        "mem_per_cpu_gb": executor.mem_per_cpu_gb,
        "qos": s.qos,
        "env_command": s.env_command,
        "venv_path": _venv_activate(executor),
        "sbatch_args": dict(s.sbatch_args),
        "max_array_size": s.max_array_size,
        "requeue": True,
    }
    name = s.job_name or f"lcla-{verb}"
    tasks = SlurmPipelineExecutor(
        pipeline=[_step(stage, logging_dir, executor.pin)],
        tasks=stage.tasks,
        workers=executor.workers or -1,
        job_name=name,
        logging_dir=str(logging_dir),
        slurm_logs_folder=str(logging_dir / "slurm_logs"),
        **common,
    )
    finish_dir = logging_dir / "finish"
    finish = SlurmPipelineExecutor(
        pipeline=[_step(stage, finish_dir, False, task=_Finish(stage.finish))],
        tasks=1,
        job_name=f"{name}-finish",
        logging_dir=str(finish_dir),
        depends=tasks,
        slurm_logs_folder=str(finish_dir / "slurm_logs"),
        **common,
    )
    return tasks, finish


def _run_slurm(stage: Stage, executor: ExecutorConfig, logging_dir: Path, verb: str) -> StageResult:
    import datatrove.executor.slurm as slurm

    tasks, finish = slurm_executors(stage, executor, logging_dir, verb)
    scripts: list[Path] = []
    ids: list[str] = []
    submit = slurm.launch_slurm_job

    def dry(contents: str, retriever: Any, *args: str) -> str:
        path = logging_dir / "dry_run" / f"job-{len(scripts)}.slurm"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("# sbatch " + " ".join(shlex.quote(a) for a in args) + "\n" + contents)
        scripts.append(path)
        return f"dry-run-{len(scripts)}"

    def record(contents: str, retriever: Any, *args: str) -> str:
        job_id = submit(contents, retriever, *args)
        ids.append(job_id)
        return job_id

    slurm.launch_slurm_job = dry if executor.dry_run else record
    try:
        finish.launch_job()  # launches its dependency (the array) first, then itself after it
    finally:
        slurm.launch_slurm_job = submit
    files = [logging_dir / "launch_script.slurm", logging_dir / "finish" / "launch_script.slurm", *scripts]
    if executor.dry_run:
        logger.info(
            "%s: dry run; job scripts written (nothing submitted): %s",
            stage.name,
            ", ".join(str(f) for f in files if f.is_file()),
        )
    else:
        logger.info(
            "%s: submitted %d task(s) as Slurm job %s and the finishing job %s after them; logs in %s. "
            "Unfinished tasks: run the same command again with --resume true",
            stage.name,
            len(tasks.get_incomplete_ranks()),
            tasks.job_id,
            finish.job_id,
            logging_dir,
        )
    return StageResult(submitted=True, files=[f for f in files if f.is_file()], job_ids=ids)


# ---------------------------------------------------------------------------------------------- ray
def ray_task_spec(executor: ExecutorConfig, tasks: int) -> dict[str, Any]:
    """The options each task is submitted to Ray with (``RayPipelineExecutor``'s, from ``--executor.*``)."""
    remote = {
        "num_cpus": executor.cpus_per_task,
        "num_gpus": executor.ray.gpus_per_task,
        "memory": int(executor.mem_per_cpu_gb * executor.cpus_per_task * 1024**3),
    }
    if executor.ray.resources:
        remote["resources"] = dict(executor.ray.resources)
    return {
        "address": executor.ray.address,
        "tasks": tasks,
        "workers": executor.workers or tasks,
        "time_s": executor.ray.time_s,
        "remote_options": remote,
    }


def ray_executor(stage: Stage, executor: ExecutorConfig, logging_dir: Path) -> Any:
    from datatrove.executor import RayPipelineExecutor

    spec = ray_task_spec(executor, stage.tasks)
    extra = {"resources": spec["remote_options"]["resources"]} if "resources" in spec["remote_options"] else None
    return RayPipelineExecutor(
        pipeline=[_step(stage, logging_dir, executor.pin)],
        tasks=stage.tasks,
        workers=spec["workers"],
        logging_dir=str(logging_dir),
        cpus_per_task=executor.cpus_per_task,
        mem_per_cpu_gb=executor.mem_per_cpu_gb,
        gpus_per_task=executor.ray.gpus_per_task,
        ray_remote_kwargs=extra,
        time=executor.ray.time_s,
    )


def _run_ray(stage: Stage, executor: ExecutorConfig, logging_dir: Path, verb: str) -> StageResult:
    import dill

    run = ray_executor(stage, executor, logging_dir)
    if executor.dry_run:
        logging_dir.mkdir(parents=True, exist_ok=True)
        spec = {
            **ray_task_spec(executor, stage.tasks),
            "ranks_to_run": incomplete_ranks(logging_dir, stage.tasks),
            "command": f"lcla-{verb} "
            + " ".join(shlex.quote(a) for a in sys.argv[1:] if not a.startswith("--executor.dry_run")),
        }
        (logging_dir / "ray_task_spec.json").write_text(json.dumps(spec, indent=2) + "\n")
        with open(logging_dir / "executor.pik", "wb") as f:
            dill.dump(run, f)
        logger.info(
            "%s: dry run; Ray task spec written (nothing submitted): %s", stage.name, logging_dir / "ray_task_spec.json"
        )
        return StageResult(submitted=True, files=[logging_dir / "ray_task_spec.json", logging_dir / "executor.pik"])
    import ray

    if not ray.is_initialized():
        ray.init(address=executor.ray.address)
    with _Watchdog(stage, logging_dir, watch_workers=False):
        run.run()
    _check_complete(stage, logging_dir, verb)
    return StageResult(submitted=False, value=stage.finish())
