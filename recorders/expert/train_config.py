"""``lcla-train-expert``'s configuration and how a run records it (kept apart from ``train.py`` so the
training callback imports it without importing the trainer). The warm start, DAgger and PPO settings are the
nested configs of ``hyperparameters`` (``--warm_start.epochs``, ``--dagger.iterations``, ``--ppo.learning_rate``).
"""

from __future__ import annotations

import functools
import json
import shlex
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

from recorders.sim.config import EnvConfig

from .checkpoint_config import git_commit
from .hyperparameters import DaggerConfig, PPOConfig, WarmStartConfig

VecEnv = Literal["dummy", "subproc"]
ExportChoice = Literal["best", "final"]


@dataclass
class TrainConfig:
    """``lcla-train-expert`` settings. Most likely to change: ``total_timesteps``, ``env.room``, ``output_dir``,
    ``export_dir``, ``num_envs``, ``seed``. The warm start, DAgger and PPO hyperparameters are the nested
    ``warm_start``, ``dagger`` and ``ppo`` configs. Why the objective and the warm start are what they are:
    docs/expert.md ("The training objective", "Warm start from a planner").
    """

    # --- task
    # training env settings (--env.room, ...): random starts in the env's default world, expert v5's (issue-8
    # physics, clipped obstacle features, nearest-first slots, the pursuit hint)
    env: EnvConfig = field(default_factory=lambda: EnvConfig(start="random"))
    # --- rooms (v2): env.room plus procedural rooms procedural_seed .. + procedural_rooms - 1; never Room B
    procedural_rooms: int = 32  # procedural training rooms (0: env.room only, as v1)
    procedural_seed: int = 0  # first procedural seed (held-out evaluation uses seeds >= 1_000_000)
    base_room_envs: int = 4  # of the num_envs training envs, these run env.room only; the rest share the others
    # --- training objective (training envs only; the env, its reward and all evaluation are unchanged).
    #   Both off (false, 0) trains on the paper's reward exactly; docs/expert.md says why not.
    subtract_max_facing: bool = True  # subtract the facing term's maximum, 5 (e - 1) dt = 0.286, every step
    collision_penalty: float = 200.0  # subtracted on the step that ends in a hard collision
    # planner behaviour cloning before PPO (--warm_start.episodes_per_goal, --warm_start.method dagger, ...)
    warm_start: WarmStartConfig = field(default_factory=WarmStartConfig)
    # DAgger rounds after the BC round when warm_start.method is dagger (--dagger.iterations, ...)
    dagger: DaggerConfig = field(default_factory=DaggerConfig)
    # --- run
    total_timesteps: int = 600_000  # env steps over all parallel envs (PPO after the warm start)
    num_envs: int = 16  # parallel envs (paper: N_env = 16)
    vec_env: VecEnv = "dummy"  # one process for all envs, or one process per env
    seed: int = 0  # seeds torch, numpy and the envs (env i gets seed + i): a fixed seed reproduces a run
    torch_threads: int = 1  # CPU threads for torch; the env is single-threaded
    device: str = "cpu"  # small MLPs run faster on CPU than on GPU in SB3
    # PPO hyperparameters, SB3 names (--ppo.learning_rate, --ppo.gamma, ...)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    # --- evaluation, logging, checkpoints
    eval_every: int = 100_000  # env steps between evaluations (also checkpoints)
    eval_episodes_per_goal: int = 2  # deterministic episodes per goal during training (seeds 12345 + i)
    eval_rooms: tuple[str, ...] = ("room_a", "procedural:900000", "procedural:900001")  # training evals (env.start)
    final_eval_episodes_per_goal: int = 30  # for the shipped card (paper: 30 per goal)
    final_eval_rooms: tuple[str, ...] = ("room_a", "room_b")  # rooms of the exported expert's evaluation
    output_dir: Path = Path("outputs/expert/v2")  # logs, checkpoints and experts of the run
    export_dir: Path | None = None  # copy the final expert + card here (e.g. recorders/expert/checkpoints/<name>)
    export: ExportChoice = "best"  # the expert exported: best training eval (SR, then SPL), or final
    resume: bool = False  # continue from output_dir/checkpoints/latest
    export_only: bool = False  # skip training: evaluate output_dir/expert_<export> and copy it to export_dir
    progress_bar: bool = True  # tqdm bars for PPO steps and evaluations


def config_dict(cfg: TrainConfig) -> dict[str, Any]:
    """``cfg`` as JSON values (nested like the config: ``{"warm_start": {...}, "dagger": {...}, "ppo": {...}}``)."""
    return json.loads(json.dumps(asdict(cfg), default=str))


def command_line() -> str:
    """The command that is running, as ``lcla-train-expert ...`` (stored in checkpoints and cards)."""
    return shlex.join(["lcla-train-expert", *sys.argv[1:]]) if sys.argv else ""


def algorithm(cfg: TrainConfig) -> str:
    """How ``cfg`` trains, in words (stored in checkpoints)."""
    ppo = "PPO (stable-baselines3)"
    if cfg.warm_start.episodes_per_goal <= 0:
        return ppo
    warm = "DAgger on the geodesic planner" if cfg.warm_start.method == "dagger" else "planner behaviour cloning"
    return f"{warm} + {ppo}" if cfg.total_timesteps > 0 else warm


@functools.cache
def run_commit() -> str:
    """The code's git commit when this process first asks (``train`` asks at its start, so edits made while a long
    run trains do not count as the code it ran)."""
    return git_commit()


def expert_config(
    cfg: TrainConfig, num_timesteps: int, wall_seconds: float, metrics: dict[str, float]
) -> dict[str, Any]:
    """What ``save_expert`` stores beside a trained expert: its env, how it was trained, its training eval."""
    return {
        "env_config": asdict(cfg.env),
        "action_scale": cfg.env.action_scale,
        "training": {
            "command": command_line(),
            "git_commit": run_commit(),
            "algorithm": algorithm(cfg),
            "config": config_dict(cfg),
            "num_timesteps": int(num_timesteps),
            "wall_seconds": round(wall_seconds, 1),
        },
        "training_eval": metrics,
    }
