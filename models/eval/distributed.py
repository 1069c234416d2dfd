"""``lcla-eval`` as tasks of the engine (``lcla_data.engine``: datatrove's local, Slurm and Ray executors).

With ``--executor.tasks`` N > 1, or a cluster executor, the run is cut into N tasks and a merge:

* Task ``rank`` runs the suite exactly as a one-process run does (every policy, room, protocol, condition, in the
  same order) but plays only its share of the jobs: the (policy, room, protocol, goal) job groups are dealt round
  robin over the tasks (``JobShare``), so a task's episodes of one goal run batched together and every task gets
  about 1/N of every suite. Its episodes go to ``<suite>/tasks/<rank>/episodes.jsonl`` through the same
  ``models.eval.outputs.Outputs`` as a one-process run, always resumed: a task killed mid-way and run again
  plays only the jobs it had not written.
* The merge is the one-process run once more, with every task's episode lines read back and nothing left to play:
  the same suite code computes ``results.json`` and ``table.md`` from the same per-job records, and writes
  ``episodes.jsonl`` in the one-process run's job order. Every metric is then that of a one-process run with the
  same seeds (a job's seed and prompt depend on the job only: ``models.eval.jobs``); timings (episodes/s,
  inference ms) are the tasks', summed over their episodes. ``tasks/`` is removed after the merge.

The noise suite draws its latent noise call by call from one generator per block, so its episodes depend on the
batch they were played in: it runs as one task.
"""

from __future__ import annotations

import json
import logging
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from lcla_data.engine import Stage, clear_engine_dir, engine_dir, run_stage

from .outputs import EPISODES, RESULTS, Outputs, config_record, read_episode_lines
from .preflight import check_run

logger = logging.getLogger(__name__)

TASKS_DIR = "tasks"
TIMING_FIELDS = ("episodes_per_s", "inference_ms", "inference_rows_per_call")  # how fast, not what was measured


@dataclass
class JobShare:
    """The job groups one task plays: the suite's blocks are visited in the same order by every task, and the k-th
    (block, goal) group met goes to task ``k % world_size``."""

    rank: int
    world_size: int
    seen: int = 0  # groups dealt so far

    def take(self, jobs: list[Any]) -> set[tuple[str, int]]:
        """The (goal, index) of the jobs of one block (in job order) that this task plays."""
        mine = set()
        for goal in dict.fromkeys(j.goal for j in jobs):
            if self.seen % self.world_size == self.rank:
                mine.add(goal)
            self.seen += 1
        return {(j.goal, j.index) for j in jobs if j.goal in mine}


def task_dir(cfg: Any, rank: int) -> Path:
    return Path(cfg.output_dir).resolve() / cfg.suite / TASKS_DIR / f"{rank:05d}"


@dataclass
class EvalTask:
    """Task ``rank`` of a distributed ``lcla-eval``: ``suite`` (a function of ``models.eval.evaluate``'s ``SUITES``)
    on this task's share of the jobs, into ``task_dir``."""

    cfg: Any  # LclaEvalConfig
    suite: Callable[..., dict[str, Any]]

    def __call__(self, rank: int, world_size: int) -> None:
        import torch

        torch.set_num_threads(1)  # as run_eval: torch's spinning threads fight llvmpipe's render threads
        cfg = replace(self.cfg, progress=False, workers=1 if self.cfg.executor.pin else self.cfg.workers)
        out = Outputs(task_dir(cfg, rank), config_record(self.cfg), resume=True)
        if out.complete:
            return
        out.share = JobShare(rank, world_size)
        out.open()
        self.suite(cfg, out, check_run(cfg))
        out.finish()


@dataclass
class EvalMerge:
    """The engine's ``finish`` of a distributed ``lcla-eval``: the one-process run over the tasks' episodes."""

    cfg: Any
    suite: Callable[..., dict[str, Any]]
    tasks: int

    def __call__(self) -> dict[str, Any]:
        cfg = self.cfg
        out = Outputs(Path(cfg.output_dir) / cfg.suite, config_record(cfg), resume=True)
        if out.complete:
            shutil.rmtree(out.directory / TASKS_DIR, ignore_errors=True)
            return out.previous
        lines, per_task = [], []
        for rank in range(self.tasks):
            directory = task_dir(cfg, rank)
            mine = read_episode_lines(directory / EPISODES)[0] if (directory / EPISODES).is_file() else []
            if (directory / RESULTS).is_file():
                per_task.append((json.loads((directory / RESULTS).read_text()), mine))
            lines += mine
        out.adopt(lines, merged_timings(per_task))
        out.open()
        self.suite(replace(cfg, progress=False), out, check_run(cfg))
        if len(out.adopted_written) != len(lines):
            raise RuntimeError(
                f"{out.directory}: the tasks wrote {len(lines)} episode lines but the suite read back "
                f"{len(out.adopted_written)}; expected every task line to be one of the run's jobs"
            )
        out.finish()
        shutil.rmtree(out.directory / TASKS_DIR, ignore_errors=True)
        logger.info(
            "%s: merged %d episodes of %d tasks\n%s",
            out.directory,
            len(lines),
            self.tasks,
            (out.directory / "table.md").read_text(),
        )
        return out.results


def merged_timings(per_task: list[tuple[dict[str, Any], list[dict[str, Any]]]]) -> dict[str, Any]:
    """A ``results.json``-shaped record of the tasks' timings (``per_task``: each task's results and episode lines),
    for the merge's read-back blocks (the main suite's rows): per (protocol, policy, room) the episodes over the
    seconds the tasks spent on them, and per policy the stages' ms per call and rows per call, weighted by each
    task's episodes."""
    results = [r for r, _ in per_task]
    lines_of = {id(r): lines for r, lines in per_task}
    merged: dict[str, Any] = {"protocols": {}}
    for protocol in {p for r in results for p in r.get("protocols", {})}:
        for name in {n for r in results for n in r.get("protocols", {}).get(protocol, {})}:
            rows = [
                (r["protocols"][protocol][name], r) for r in results if name in r.get("protocols", {}).get(protocol, {})
            ]
            row: dict[str, Any] = {"episodes_per_s": {}}
            weights = []
            for room in {k for t, _ in rows for k in t.get("episodes_per_s", {})}:
                episodes = seconds = 0.0
                for task_row, task in rows:
                    rate = task_row.get("episodes_per_s", {}).get(room)
                    count = _count(lines_of[id(task)], task_row, name, protocol, room)
                    if rate and count:
                        episodes, seconds = episodes + count, seconds + count / rate
                row["episodes_per_s"][room] = episodes / seconds if seconds else None
            for task_row, task in rows:
                count = sum(
                    _count(lines_of[id(task)], task_row, name, protocol, room)
                    for room in task_row.get("episodes_per_s", {})
                )
                if task_row.get("inference_ms") and count:
                    weights.append((count, task_row))
            total = sum(w for w, _ in weights)
            if total:
                row["inference_ms"] = {
                    k: sum(w * t["inference_ms"][k] for w, t in weights) / total for k in weights[0][1]["inference_ms"]
                }
                row["inference_rows_per_call"] = sum(w * t["inference_rows_per_call"] for w, t in weights) / total
            merged["protocols"].setdefault(protocol, {})[name] = row
    return merged


def _count(lines: list[dict[str, Any]], row: dict[str, Any], key: str, protocol: str, room: str) -> int:
    """A task's episode lines of the main-table row ``key`` (its policy name, or ``<name>:<path>`` where two
    checkpoints share a name: matched by the row's ``policy`` and ``source``) in ``protocol`` and ``room``."""
    policy, source = row.get("policy", key), row.get("source")
    return sum(
        1
        for line in lines
        if (line.get("policy"), line.get("protocol"), line.get("room")) == (policy, protocol, room)
        and (source is None or line.get("source") == source)
    )


def run_distributed(cfg: Any, out: Outputs, suite: Callable[..., dict[str, Any]]) -> dict[str, Any] | None:
    """``lcla-eval`` as ``cfg.executor.tasks`` engine tasks and their merge (module doc). Returns the merged results,
    or None when the run was handed to Slurm (the merge runs there, after the tasks)."""
    tasks = cfg.executor.tasks or 1
    logs = engine_dir(cfg.executor, out.directory / TASKS_DIR, out.directory)
    if not out.resumed:
        clear_engine_dir(logs)
    out.open()  # eval_config.json first, as a one-process run: a resume compares its settings
    stage = Stage(
        "eval",
        EvalTask(cfg, suite),
        tasks,
        EvalMerge(cfg, suite, tasks),
        progress=_EpisodeCounter(cfg, tasks, cfg.progress).poll,
    )
    result = run_stage(stage, cfg.executor, logs, "eval")
    return None if result.submitted else result.value


@dataclass
class _EpisodeCounter:
    """A progress bar of the episodes every task has written so far (polled by the engine's watchdog)."""

    cfg: Any
    tasks: int
    enabled: bool
    bar: Any = field(default=None, init=False)

    def poll(self) -> None:
        if not self.enabled:
            return
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(unit="ep", desc=f"eval {self.cfg.suite} ({self.tasks} tasks)", dynamic_ncols=True)
        done = 0
        for rank in range(self.tasks):
            path = task_dir(self.cfg, rank) / EPISODES
            if path.is_file():
                done += path.read_bytes().count(b"\n")
        self.bar.update(done - self.bar.n)
