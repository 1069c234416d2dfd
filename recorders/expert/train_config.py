"""``lcla-train-expert``'s configuration and how a run records it (kept apart from ``train.py`` so the
training callback imports it without importing the trainer)."""

from __future__ import annotations

import functools
import json
import shlex
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

from recorders.sim.config import EnvConfig

VecEnv = Literal["dummy", "subproc"]
ExportChoice = Literal["best", "final"]
WarmStart = Literal["bc", "dagger"]


@dataclass
class TrainConfig:
    """Every PPO hyperparameter is a field here. Most likely to change: ``total_timesteps``, ``env.room``,
    ``output_dir``, ``export_dir``, ``num_envs``, ``seed``. Why the objective and the warm start are what
    they are: docs/expert.md ("The training objective", "Warm start from a planner").
    """

    # --- task
    # training env settings (--env.room, ...): random starts in the env's default world (issue-8 physics, clipped
    # obstacle features, nearest-first slots; experts v2 and v3 had xy slots: --env.obstacle_order xy)
    env: EnvConfig = field(default_factory=lambda: EnvConfig(start="random"))
    # --- rooms (v2): env.room plus procedural rooms procedural_seed .. + procedural_rooms - 1; never Room B
    procedural_rooms: int = 32  # procedural training rooms (0: env.room only, as v1)
    procedural_seed: int = 0  # first procedural seed (held-out evaluation uses seeds >= 1_000_000)
    base_room_envs: int = 4  # of the num_envs training envs, these run env.room only; the rest share the others
    # --- training objective (training envs only; the env, its reward and all evaluation are unchanged)
    subtract_max_facing: bool = True  # subtract the facing term's maximum, 5 (e - 1) dt = 0.286, every step
    collision_penalty: float = 200.0  # subtracted on the step that ends in a hard collision
    #   Both off (false, 0) trains on the paper's reward exactly; docs/expert.md says why not.
    # --- warm start: behaviour cloning of a geodesic planner (privileged: world pose + occupancy map)
    warm_start_episodes_per_goal: int = 16  # planner episodes per goal in env.room (0: PPO from scratch)
    warm_start_episodes_per_goal_procedural: int = 2  # planner episodes per goal in each procedural room
    warm_start_noise: float = 0.3  # std of the Gaussian noise on executed planner actions (labels are clean)
    warm_start_epochs: int = 15  # BC epochs (actor: MSE to planner actions; critic: MSE to returns)
    warm_start_clearance: float = 0.17  # m the planner keeps from obstacles beyond the robot radius
    warm_start_label_clip: float = 1.0  # planner labels clipped to +- this (0.5 = the 20 rad/s wheel limit; 1: the box)
    # --- DAgger (warm_start dagger; docs/expert.md "Expert v3"): after the BC round, roll out the student,
    #     label every visited state with the planner's action there, aggregate, refit; repeat
    warm_start: WarmStart = "bc"  # bc: one-shot cloning of the planner demos; dagger: then DAgger rounds
    dagger_iterations: int = 6  # DAgger rounds after the BC round
    dagger_episodes_per_goal: int = 4  # student episodes per goal in env.room per round
    dagger_episodes_procedural: int = 600  # student episodes per round in the procedural rooms (random room, goal)
    dagger_beta: float = 0.5  # round 1's probability that a step executes the planner's action (else the student's)
    dagger_beta_decay: float = 0.5  # round i's beta = dagger_beta * dagger_beta_decay ** (i - 1)
    dagger_epochs: int = 4  # epochs over the aggregated data per round, continuing from the current weights
    dagger_max_minutes: float = 0.0  # > 0: start no new round after this many minutes of warm start
    dagger_select: bool = True  # keep the round with the best eval_rooms mean SR (then SPL), else the last
    # --- run
    total_timesteps: int = 600_000  # env steps over all parallel envs (PPO after the warm start)
    num_envs: int = 16  # parallel envs (paper: N_env = 16)
    vec_env: VecEnv = "dummy"  # one process for all envs, or one process per env
    seed: int = 0  # seeds torch, numpy and the envs (env i gets seed + i): a fixed seed reproduces a run
    torch_threads: int = 1  # CPU threads for torch; the env is single-threaded
    device: str = "cpu"  # small MLPs run faster on CPU than on GPU in SB3
    # --- PPO (SB3 names)
    learning_rate: float = 5e-5  # Adam step size, linearly decayed to lr_final_fraction of it (small: fine-tuning)
    lr_final_fraction: float = 0.1  # the learning rate at the end, as a fraction of learning_rate
    n_steps: int = 256  # rollout length per env; batch = n_steps * num_envs (4096)
    batch_size: int = 1024  # minibatch size
    n_epochs: int = 5  # passes over each rollout
    gamma: float = 0.99  # discount (horizon ~100 steps, enough to value a detour around furniture)
    gae_lambda: float = 0.95  # GAE lambda
    clip_range: float = 0.1  # PPO ratio clip
    ent_coef: float = 0.0  # entropy bonus
    vf_coef: float = 0.5  # value-loss weight
    max_grad_norm: float = 1.0  # gradient clipping
    target_kl: float | None = 0.02  # early-stop an update when KL exceeds this (None: off)
    log_std_init: float = -2.0  # initial log std (std 0.14: explore near the cloned actor; |a| > 0.5 saturates)
    ortho_init: bool = True  # SB3's orthogonal init
    critic_dims: tuple[int, ...] = (256, 256)  # value MLP (not shipped with the expert)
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
    """``cfg`` as JSON values."""
    return json.loads(json.dumps(asdict(cfg), default=str))


def command_line() -> str:
    """The command that is running, as ``lcla-train-expert ...`` (stored in checkpoints and cards)."""
    return shlex.join(["lcla-train-expert", *sys.argv[1:]]) if sys.argv else ""


def algorithm(cfg: TrainConfig) -> str:
    """How ``cfg`` trains, in words (stored in checkpoints)."""
    ppo = "PPO (stable-baselines3)"
    if cfg.warm_start_episodes_per_goal <= 0:
        return ppo
    warm = "DAgger on the geodesic planner" if cfg.warm_start == "dagger" else "planner behaviour cloning"
    return f"{warm} + {ppo}" if cfg.total_timesteps > 0 else warm


@functools.cache
def run_commit() -> str:
    """The code's git commit when this process first asks (``train`` asks at its start, so edits made while a long
    run trains do not count as the code it ran)."""
    from .checkpoint import git_commit

    return git_commit()


def expert_config(cfg: TrainConfig, num_timesteps: int, wall_seconds: float,
                  metrics: dict[str, float]) -> dict[str, Any]:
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
