"""``lcla-record``: roll out the frozen expert and write a LeRobot v3.0 dataset.

Per frame: the egocentric RGB image (video), the 159-d privileged state, the expert's latents at
512/256/128, the expert's action, the robot pose, the goal (index, position, variant), episode
metadata (seed, outcome, path lengths) and the episode's prompt as LeRobot's ``task``. Keys and
shapes: ``lcla_data.schema``. The room's prompt set and layout go to ``meta/lcla_prompts.json`` and
``meta/lcla_room.json``.

Episode ``j`` of shard ``i`` (of ``N``) uses env seed ``seed + j * N + i`` and goal
``goals[(j * N + i) % len(goals)]``: shards are seed-disjoint and goals are balanced. Shards record
into ``<root>.partial/shard-XX`` (crash-safe, see ``lcla_data.shards``). When all are done, one shard
is moved into place (``publish_one_shard``) and several are renamed into one dataset with distinct
file indices (``publish_shards``): no video file is copied, and only the data files of shards after
the first are rewritten (renumbered). ``--resume`` continues a killed run, also one killed after the
last frame or during publishing.

Each shard is one task of the engine (``lcla_data.engine``, datatrove's executors): ``--executor.type local``
(the default) runs min(shards, cores) at a time on this machine, ``slurm`` submits them as a job array and the
publish as a job after it, ``ray`` runs them on a Ray cluster. A shard whose task was killed is rerun by the next
``--resume true`` from its last committed episode; datatrove's completion files skip the finished ones.

Usage::

    lcla-record --preset demo --root outputs/datasets/room_a_demo
    lcla-record --preset paper --root outputs/datasets/room_a_paper   # 2 shard workers on >= 2 cores
    lcla-record --env.room room_b --env.image_size "[128,128]" --video.crf 20 --root outputs/datasets/room_b
    lcla-record --preset demo --resume true     # after a crash or kill
    lcla-record --preset paper --num_workers 64 --executor.type slurm --executor.slurm.partition cpu
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import shutil
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from lcla_data import schema
from lcla_data.cli import CommandError, run_cli
from lcla_data.dataset import check_dataset, write_meta
from lcla_data.engine import Stage, clear_engine_dir, engine_dir, run_stage
from lcla_data.hub import check_can_push, push_folder
from lcla_data.shards import ShardWriter, publish_one_shard, publish_shards, read_progress
from recorders.prompts import room_prompt_set
from recorders.record_config import RecordConfig
from recorders.rollout import Driver, episode_stream, load_expert_for
from recorders.sim import make_env
from recorders.sim.layout import room_layout

logger = logging.getLogger(__name__)

# Fields that must match between a run and its --resume (a different value would mix two datasets).
PLAN_FIELDS = (
    "env",
    "video",
    "seed",
    "num_workers",
    "keep",
    "stochastic",
    "noise_std",
    "camera",
    "depth",
    "expert",
    "random_expert_seed",
)


def _plan(cfg: RecordConfig) -> dict[str, Any]:
    """The settings a --resume must repeat, as JSON values (tuples become lists)."""
    return json.loads(json.dumps({k: v for k, v in asdict(cfg).items() if k in PLAN_FIELDS}, default=str))


# ---------------------------------------------------------------------------------------------- shards
def _expert_name(cfg: RecordConfig) -> str:
    return (
        f"random(seed={cfg.random_expert_seed})"
        if cfg.random_expert_seed is not None
        else (cfg.expert or "the shipped default expert")
    )


def _return_freed_memory() -> None:
    """Hand the heap's freed pages back to the OS (glibc ``malloc_trim``) after an episode: its images (~40 MB)
    land in the heap once glibc's adaptive mmap threshold has grown, and the peak resident size of a shard
    worker over a 4,000-frame recording went from 1,430 to 1,382 MB. A no-op without glibc."""
    import ctypes

    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6").malloc_trim(0)


def record_shard(
    cfg: RecordConfig,
    shard: int,
    shard_root: Path,
    target_frames: int,
    report: Any = None,
    driver: Driver | None = None,
) -> dict[str, Any]:
    """Record shard ``shard`` into ``shard_root`` until it holds ``target_frames`` kept frames (``driver``: see
    ``record_dataset``)."""
    features = schema.recording_features(tuple(cfg.env.image_size), cfg.camera, depth=cfg.depth)
    writer = ShardWriter(shard_root, cfg.repo_id, features, schema.FPS, resume=cfg.resume, video=cfg.video)
    extra = writer.extra
    extra.setdefault("attempts", 0)
    extra.setdefault("discarded", 0)
    needed_episodes = max(1, math.ceil(target_frames / 150))
    max_attempts = cfg.max_attempts or 20 + 20 * needed_episodes
    if writer.progress["frames"] < target_frames:
        with contextlib.closing(episode_stream(cfg, shard, extra["attempts"], cfg.pipeline, driver)) as episodes:
            while writer.progress["frames"] < target_frames:
                if extra["attempts"] >= max_attempts:
                    raise CommandError(
                        f"shard {shard}: {extra['attempts']} episodes attempted (max_attempts={max_attempts}) but "
                        f"only {writer.progress['frames']} of {target_frames} frames kept with keep={cfg.keep!r}; "
                        f"is the expert ({_expert_name(cfg)}) trained for {cfg.env.room}? Use --keep all or a "
                        "better expert."
                    )
                episode = next(episodes)
                if episode.attempt != extra["attempts"]:
                    raise RuntimeError(
                        f"shard {shard}: got episode attempt {episode.attempt}, expected {extra['attempts']}"
                    )
                extra["attempts"] = episode.attempt + 1
                if cfg.keep == "success" and episode.outcome != 0:
                    extra["discarded"] += 1
                    writer.note()
                else:
                    for i in range(episode.num_frames):
                        writer.add_frame({**{k: v[i] for k, v in episode.frames.items()}, schema.TASK: episode.task})
                    writer.save_episode(episode.num_frames)
                del episode
                _return_freed_memory()
                if report is not None:
                    report(shard, writer.progress)
    writer.finalize()
    return {"shard": shard, **{k: writer.progress[k] for k in ("episodes", "frames")}, **extra}


SHARD_WORKER_PRELOAD = (
    "torch",
    "lerobot.datasets.lerobot_dataset",
    "recorders.record",
    "recorders.rollout",
    "lcla_data.shards",
)  # imported once by the forkserver the shard workers fork from


def shard_root(work: Path, shard: int) -> Path:
    return work / f"shard-{shard:02d}"


@dataclass
class RecordShards:
    """The engine task of ``lcla-record`` (``lcla_data.engine``): task ``rank`` records shard ``rank`` into
    ``<root>.partial/shard-<rank>`` until it holds its target frames. Always with ``resume``: a shard found there
    is this run's own, left by a killed attempt of the task, and is continued from its last committed episode."""

    cfg: RecordConfig  # resolved, root absolute
    targets: list[int]  # kept frames per shard

    def __call__(self, rank: int, world_size: int) -> None:
        if world_size != len(self.targets):
            raise ValueError(
                f"record: the engine runs {world_size} tasks; this recording has {len(self.targets)} shards"
            )
        work = partial_dir(self.cfg.root)
        started = time.time()
        result = record_shard(replace(self.cfg, resume=True), rank, shard_root(work, rank), self.targets[rank])
        write_meta(work, f"tasks/shard-{rank:02d}.json", {**result, "started": started, "ended": time.time()})


@dataclass
class PublishRecording:
    """The engine's ``finish`` of ``lcla-record``, once every shard is complete (in the driver, or the Slurm job after
    the shards'): the shards published as one dataset at ``root`` with the lcla meta, then ``<root>.partial``
    removed. Every step can be stopped and redone (``recorded.json`` first, then the publish)."""

    cfg: RecordConfig
    expert: dict[str, Any]

    def __call__(self) -> Path:
        cfg = self.cfg
        root, work, n = cfg.root, partial_dir(cfg.root), cfg.num_workers
        shard_roots = [shard_root(work, i) for i in range(n)]
        recorded_path = work / "recorded.json"  # written once every shard is complete: a resume only publishes
        if recorded_path.is_file():
            recorded = json.loads(recorded_path.read_text())
        else:
            recorded = _collect_shards(work, n)
            write_meta(work, recorded_path.name, recorded)
        results, elapsed = recorded["shards"], recorded["wall_seconds"]

        t_publish = time.perf_counter()
        if n == 1:  # moved into place, not copied: data and videos stay where the shard wrote them
            merged = publish_one_shard(shard_roots[0])
        else:  # the shards' files renamed into one dataset (a publish stopped by a kill is finished)
            merged = publish_shards(shard_roots, work / "merged")
        env = make_env(replace(cfg.env, image_size=(16, 16)))  # geometry only: no frame is rendered
        write_meta(merged, schema.PROMPTS_META, room_prompt_set(env.spec_room))
        write_meta(
            merged,
            schema.ROOM_META,
            {
                "format_version": schema.LCLA_FORMAT_VERSION,
                "repo_id": cfg.repo_id,
                **room_layout(env),
                "camera": cfg.camera,
                "image_size": list(cfg.env.image_size),
                "depth": {"key": schema.depth_key(cfg.camera), "max_m": schema.DEPTH_MAX_M} if cfg.depth else None,
                "latent_dims": list(schema.LATENT_DIMS),
                "action_tap": schema.DEFAULT_LATENT_DIM,
                "outcomes": list(schema.OUTCOMES),
                "expert": self.expert,  # its weights_hash = a policy's expert_hash; check_dataset_expert compares
                "recording": {
                    **_plan(cfg),
                    "num_frames": cfg.num_frames,
                    "shards": results,
                    "extra": cfg.extra,
                    "wall_seconds": elapsed,
                },
            },
        )
        check_dataset(merged)  # refuse to publish a dataset LeRobot cannot read
        merged.rename(root)
        shutil.rmtree(work)
        logger.info(
            "%s: recorded in %.1f s, published in %.1f s (%s)",
            root,
            elapsed,
            time.perf_counter() - t_publish,
            "one shard moved into place" if n == 1 else f"{n} shards moved into place",
        )
        return root


def _collect_shards(work: Path, n: int) -> dict[str, Any]:
    """Per shard: episodes, frames and counters (from its last commit); ``wall_seconds``: from the first task's start
    to the last one's end, as their result files give them (the invocations that completed them)."""
    results, spans = [], []
    for i in range(n):
        progress = read_progress(shard_root(work, i)) or {"episodes": 0, "frames": 0, "extra": {}}
        results.append(
            {"shard": i, "episodes": progress["episodes"], "frames": progress["frames"], **progress["extra"]}
        )
        task = work / "tasks" / f"shard-{i:02d}.json"
        if task.is_file():
            spans.append(json.loads(task.read_text()))
    wall = max(t["ended"] for t in spans) - min(t["started"] for t in spans) if spans else 0.0
    return {"shards": results, "wall_seconds": round(wall, 2)}


def _expert_summary(cfg: RecordConfig) -> dict[str, Any]:
    """The expert's config fields and ``weights_hash`` for ``meta/lcla_room.json``, checked against the schema."""
    expert = load_expert_for(cfg)
    if tuple(expert.latent_taps) != schema.LATENT_DIMS or expert.obs_dim != schema.STATE_DIM:
        raise ValueError(
            f"expert {expert.config.get('source')}: latent taps {expert.latent_taps} and state width "
            f"{expert.obs_dim}; the dataset schema expects {schema.LATENT_DIMS} and {schema.STATE_DIM}"
        )
    return {
        **{k: v for k, v in expert.config.items() if isinstance(v, str | int | float | list | dict)},
        "weights_hash": expert.weights_hash(),
    }


def _expert_meta(cfg: RecordConfig) -> dict[str, Any]:
    """``_expert_summary``. When several shards run on this machine it runs in a short-lived process: this one only
    waits for the workers and publishes, and never holds torch (~700 MB resident) beside them."""
    if cfg.num_workers == 1 or cfg.executor.type != "local":
        return _expert_summary(cfg)
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) as pool:
        return pool.submit(_expert_summary, cfg).result()


def partial_dir(root: Path) -> Path:
    return root.with_name(root.name + ".partial")


def record_dataset(config: RecordConfig, driver: Driver | None = None) -> Path:
    """Record (or resume) the dataset ``config.root`` and return its path (on Slurm: where the finishing job
    will publish it; the command returns once the jobs are submitted).

    ``driver`` (on-policy data, ``models.online``): ``driver(image, task, state, expert_action) -> action`` chooses
    the action executed at each step (a learner, or a mixture of it and the expert) while every frame keeps the
    frozen expert's latents and action as its labels; it runs in this process (one shard, no pipeline, no engine:
    a live policy does not travel), renders every step and keeps every episode (``keep="all"``: the learner's
    failures are the states DAgger needs)."""
    if driver is not None:
        config = replace(
            config,
            num_workers=1,
            pipeline=False,
            keep="all",
            executor=replace(config.executor, type="local", tasks=None, workers=None),
        )
    cfg = config.resolved()
    cfg = replace(cfg, root=cfg.root.resolve())  # tasks may run elsewhere (another cwd, a cluster node)
    root, work = cfg.root, partial_dir(cfg.root)
    if root.exists():
        if cfg.resume and (root / "meta" / "info.json").is_file():
            shutil.rmtree(work, ignore_errors=True)  # a kill between publishing root and cleaning up
            logger.info("%s: already complete; nothing to resume", root)
            return root
        raise FileExistsError(f"{root}: already exists; choose another --root or remove it")
    if cfg.push_to_hub and cfg.executor.type == "slurm":
        raise ValueError(
            "push_to_hub: a Slurm run publishes the dataset in a later job; expected --push_to_hub "
            "false with --executor.type slurm (push the finished dataset with lcla-record's "
            "--resume true --push_to_hub true once it is there)"
        )
    expert = _expert_meta(cfg)  # fail on a missing or mismatched expert before writing anything
    plan = _plan(cfg)
    plan_path = work / "plan.json"
    logs = engine_dir(cfg.executor, work, root)
    untouched = work.is_dir() and {p.name for p in work.iterdir()} <= {plan_path.name}  # a dry run's, or no shard yet
    if work.exists():
        if not cfg.resume and not untouched:
            raise FileExistsError(
                f"{work}: an interrupted run is there; continue it with --resume true (same settings) or remove it"
            )
        old = json.loads(plan_path.read_text()) if plan_path.is_file() else {}
        diff = {k: (old.get(k), plan[k]) for k in plan if old.get(k) != plan[k]}
        if diff:
            raise ValueError(f"{plan_path}: --resume with different settings {{field: (recorded, now)}} = {diff}")
    else:
        clear_engine_dir(logs)
    work.mkdir(parents=True, exist_ok=True)
    plan_path.write_text(json.dumps(plan, indent=1))

    n = cfg.num_workers
    targets = [cfg.num_frames // n + (1 if i < cfg.num_frames % n else 0) for i in range(n)]
    publish = PublishRecording(cfg, expert)
    if (work / "recorded.json").is_file():  # every shard was complete: only the publish is left
        return publish()
    if driver is not None:
        started = time.time()
        result = record_shard(
            cfg,
            0,
            shard_root(work, 0),
            targets[0],
            driver=driver,
            report=_ProgressBar(cfg, [shard_root(work, 0)], targets).report,
        )
        write_meta(work, "tasks/shard-00.json", {**result, "started": started, "ended": time.time()})
        return publish()
    return _run_shards(cfg, targets, publish, logs)


class _ProgressBar:
    """The recording's progress bar in the driver: frames kept and episodes kept/discarded, summed over the shards'
    last commits (``poll``, from the engine's watchdog thread) or reported by an in-process shard (``report``)."""

    def __init__(self, cfg: RecordConfig, shard_roots: list[Path], targets: list[int]):
        from tqdm import tqdm

        self.shard_roots = shard_roots
        self.bar = tqdm(
            total=sum(targets),
            unit="frame",
            desc=f"record {cfg.env.room}",
            disable=not cfg.progress,
            dynamic_ncols=True,
        )

    def report(self, shard: int, progress: dict[str, Any]) -> None:
        self._show({shard: progress})

    def poll(self) -> None:
        self._show({})

    def _show(self, fresh: dict[int, dict[str, Any]]) -> None:
        progress = [
            fresh.get(i) or read_progress(r) or {"frames": 0, "episodes": 0, "extra": {}}
            for i, r in enumerate(self.shard_roots)
        ]
        frames = sum(int(p["frames"]) for p in progress)
        self.bar.update(frames - self.bar.n)
        kept = sum(int(p["episodes"]) for p in progress)
        attempts = sum(int(p.get("extra", {}).get("attempts", 0)) for p in progress)
        self.bar.set_postfix(kept=kept, discarded=attempts - kept)

    def close(self) -> None:
        self.bar.close()


def _run_shards(cfg: RecordConfig, targets: list[int], publish: PublishRecording, logs: Path) -> Path:
    """The shards as tasks of the engine (``--executor``), then ``publish`` once all are complete; returns the root."""
    work = partial_dir(cfg.root)
    shown = cfg.progress and cfg.executor.type != "slurm"  # Slurm: the command returns once the jobs are queued
    bar = _ProgressBar(replace(cfg, progress=shown), [shard_root(work, i) for i in range(len(targets))], targets)
    stage = Stage(
        "record", RecordShards(cfg, targets), len(targets), publish, progress=bar.poll, preload=SHARD_WORKER_PRELOAD
    )
    try:
        run_stage(stage, cfg.executor, logs, "record")
    finally:
        bar.close()
    return cfg.root


def _record_command(cfg: RecordConfig) -> Path:
    if cfg.push_to_hub:
        check_can_push(cfg.repo_id)  # before any work: offline fails in one line, not after the recording
    root = record_dataset(cfg)
    if not (root / "meta" / "info.json").is_file():  # submitted to Slurm, or a dry run: published later
        return root
    info = json.loads((root / "meta" / "info.json").read_text())
    logger.info("wrote %s: %d episodes, %d frames", root, info["total_episodes"], info["total_frames"])
    if cfg.push_to_hub:
        from hub_cards.dataset import dataset_card  # lazy: upward (UPWARD_EXCEPTIONS)

        dataset_card(root, cfg.repo_id).save(root / "README.md")
        push_folder(root, cfg.repo_id, "dataset", "lcla-record")
    return root


def main(argv: list[str] | None = None) -> None:
    run_cli("record", RecordConfig, _record_command, argv)


if __name__ == "__main__":
    main()
