"""``lcla-eval``'s settings: ``LclaEvalConfig`` (every flag, ``--help``'s source) and its nested policy choice."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from lcla_data.engine import ExecutorConfig
from recorders.sim.config import EnvConfig

from .checkpoints import EXPERT

Suite = Literal["main", "latent-dim", "backbones", "robustness", "noise"]


@dataclass
class EvalPolicyConfig:
    path: str = EXPERT  # "expert" (shipped), "expert:<dir>", an lcla or stock LeRobot (act, ...) checkpoint / train dir
    device: str = "cpu"  # torch device of the policy and its backbone
    backbone: str | None = None  # load the policy over this backbone instead of the one it records


@dataclass
class LclaEvalConfig:
    """``lcla-eval`` settings. Most often changed: ``policies`` / ``policy.path``, ``rooms``, ``protocols``,
    ``episodes_per_goal``, ``suite``."""

    suite: Suite = "main"  # which experiment: main table, latent-dim, backbones, robustness, noise
    policy: EvalPolicyConfig = field(default_factory=EvalPolicyConfig)  # one policy (--policy.path), like lerobot
    policies: list[str] = field(default_factory=list)  # several policies (paths or "expert"); overrides policy.path
    rooms: list[str] = field(default_factory=lambda: ["room_a", "room_b"])  # rooms to evaluate in
    protocols: list[str] = field(default_factory=lambda: ["paper"])  # start protocols: paper and/or random
    episodes_per_goal: int = 30  # episodes per goal object (paper: 30)
    goals: list[str] | None = None  # evaluate these goals only (None: every goal of the room)
    max_goals: int | None = None  # evaluate the room's first max_goals goals only (None: all; quick runs)
    seed: int = 10_000  # episode i of every goal uses env seed seed + i
    num_envs: int = 8  # envs stepping together (one batched backbone call per step)
    workers: int = 2  # threads stepping the envs in that many lockstep groups (one core each; 1: one loop)
    exact_batching: bool = False  # every policy call on exactly 8 rows: bit-identical episodes for any num_envs/workers
    fast_backbone: bool = True  # backbone layers in faster forms, equal to float rounding; false: transformers' own
    env: EnvConfig = field(default_factory=lambda: EnvConfig(domain_randomization=False))  # the world's settings
    output_dir: Path = Path("outputs/eval")  # results go to output_dir/<suite>/
    noise_sigmas: list[float] = field(default_factory=lambda: [0.0, 1.0, 2.0, 3.0])  # noise suite: latent std
    rerun: bool = False  # also log rollouts (with LCLAA's attention) to output_dir/<suite>/eval.rrd
    rerun_episodes: int = 2  # episodes per policy and room written to the recording
    web: bool = False  # serve the recording in Rerun's web viewer
    web_host: str = "127.0.0.1"  # interface the web viewer and its gRPC server listen on (0.0.0.0: all)
    web_port: int = 9090  # HTTP port of the web viewer (its gRPC server takes the next one)
    progress: bool = True  # progress bars
    resume: bool = False  # continue the interrupted run in output_dir/<suite>/ (same settings): skip finished episodes
    # where the episodes are played: --executor.tasks N > 1 or a cluster (slurm, ray) cuts the run into N engine
    # tasks of (policy, room, protocol, goal) job groups, merged into one results.json (models.eval.distributed)
    executor: ExecutorConfig = field(default_factory=ExecutorConfig)
