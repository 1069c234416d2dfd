"""``lcla-record``'s settings, ``RecordConfig`` (kept apart from ``record.py`` so the dataset card reads the
defaults a recording is compared with without importing the recorder)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from lcla_data import schema
from lcla_data.cli import check_choices
from lcla_data.engine import ExecutorConfig, local_workers
from lcla_data.video import VideoConfig
from recorders.sim.config import EnvConfig

Preset = Literal["demo", "paper"]  # choices are named aliases: draccus reads no help beside a quoted annotation
Keep = Literal["success", "all"]
PRESETS: dict[str, int] = {  # frames to record when --num_frames is left unset
    "demo": 3000,  # minutes on a 2-core CPU
    "paper": 52_000,  # paper: 52k expert steps in Room A
}
DEFAULT_NUM_FRAMES = PRESETS["demo"]
PAPER_WORKERS = 2  # --preset paper's shard processes where there are as many cores (issue 11: <= 6 min on 2 cores)


@dataclass
class RecordConfig:
    """``lcla-record`` settings. Most often changed: ``preset``, ``root``, ``num_frames``, ``num_workers``,
    ``resume``, ``keep``, ``env.room``."""

    root: Path = Path("outputs/datasets/room_a_expert")  # the dataset written (must not exist unless resume)
    repo_id: str = "lcla/room_a_expert"  # the LeRobot repo id stored in meta (never contacted)
    preset: Preset | None = None  # sets num_frames when unset: demo 3000, paper 52000
    num_frames: int | None = None  # frames to keep in total (None: the preset's, else 3000); may overshoot
    # the world (room, image size, episode length, ...); random starts by default (issue 8: many distinct routes),
    # --env.start=fixed reproduces the appendix's fixed start
    env: EnvConfig = field(default_factory=lambda: EnvConfig(start="random"))
    video: VideoConfig = field(default_factory=VideoConfig)  # how the camera is encoded
    camera: str = schema.DEFAULT_CAMERA  # camera name in the dataset's feature keys
    depth: bool = False  # also record the camera's depth as observation.images.<camera>_depth (uint8 video, 0-10 m)
    expert: str | None = None  # expert directory or shipped name: v5, room_a (v1) (None: the newest shipped)
    random_expert_seed: int | None = None  # use FrozenExpert.random(seed) instead of a checkpoint (tests)
    stochastic: bool = False  # add Gaussian exploration noise to the executed action (labels stay clean)
    noise_std: float = 0.1  # std of that noise, in action units ([-1, 1] wheel commands)
    keep: Keep = "success"  # keep successful episodes only, or every episode
    seed: int = 0  # base env seed
    # shards of episodes, one engine task each (None: --executor.tasks, else 2 with --preset paper on >= 2 cores,
    # else 1); on this machine min(shards, cores) record at once (--executor.workers); the shard count sets seeds
    num_workers: int | None = None
    resume: bool = False  # continue a killed run: keep committed episodes, drop the partial one
    max_attempts: int | None = None  # episodes per shard before giving up (None: 20 + 20 per 150 frames needed)
    progress: bool = True  # progress bar with frames/s and episodes kept/discarded
    # Simulate in a separate process ahead of LeRobot's writer (None: on when there are >= 2 cores per
    # worker). Measured on 2 cores, 3,000 frames end to end: 131 frames/s pipelined vs 106 in one process.
    pipeline: bool | None = None
    extra: dict[str, Any] = field(default_factory=dict)  # free-form, stored in meta/lcla_room.json
    push_to_hub: bool = False  # upload the finished dataset (and its card) to the Hub as repo_id (needs a token)
    # where the shards run: local (this machine, the default), slurm or ray (lcla_data.engine, docs/scaling.md)
    executor: ExecutorConfig = field(default_factory=ExecutorConfig)

    def resolved(self) -> RecordConfig:
        """A copy with the preset applied and every field checked."""
        check_choices(self)
        num_frames = self.num_frames or PRESETS.get(self.preset or "", DEFAULT_NUM_FRAMES)
        env = replace(self.env, image_size=tuple(self.env.image_size))
        env.validate()
        self.executor.validate()
        tasks = self.executor.tasks
        if tasks is not None and self.num_workers is not None and tasks != self.num_workers:
            raise ValueError(
                f"executor.tasks: found {tasks} beside --num_workers {self.num_workers}; both are the "
                "number of shards: expected one of them, or the same value"
            )
        num_workers = self.num_workers or tasks
        if num_workers is None:
            num_workers = PAPER_WORKERS if self.preset == "paper" and (os.cpu_count() or 1) >= PAPER_WORKERS else 1
        out = replace(self, root=Path(self.root), num_frames=num_frames, env=env, num_workers=num_workers)
        if num_workers < 1:
            raise ValueError(f"num_workers: expected >= 1, found {num_workers}")
        if num_frames < 1:
            raise ValueError(f"num_frames: expected >= 1, found {num_frames}")
        if out.pipeline is None:  # a producer process per shard where each has a second core for it
            if self.executor.pin:
                out.pipeline = False  # a pinned task has one core
            elif self.executor.type == "local":
                out.pipeline = (os.cpu_count() or 1) >= 2 * local_workers(self.executor, num_workers)
            else:
                out.pipeline = self.executor.cpus_per_task >= 2
        return out
