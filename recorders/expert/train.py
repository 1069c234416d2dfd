"""``lcla-train-expert``: PPO (Stable-Baselines3) for the privileged expert on the vectorised env.

    lcla-train-expert --output_dir outputs/expert/room_a --export_dir recorders/expert/checkpoints/room_a

(the defaults are the shipped Room A expert's settings). Writes under ``output_dir``: ``progress.csv``
and TensorBoard events (SB3's logger: losses, rollout returns and success, ``eval/*``),
``monitor.csv`` (one row per episode), ``checkpoints/latest`` and ``checkpoints/best`` (training
state for ``--resume true``: safetensors + JSON, no pickles), and ``expert_best/``, ``expert_final/``
(frozen experts in the format ``load_expert`` reads). With ``export_dir`` the chosen expert is
evaluated (``final_eval_*``) and copied there with a ``README.md`` card; ``--export_only true`` does
only that, for an existing ``output_dir``.
"""
from __future__ import annotations

import json
import math
import shlex
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import draccus
import gymnasium as gym

from .evaluate import evaluate_policy

# torch and stable-baselines3 are imported inside the functions that need them, so `--help` is fast.


@dataclass
class TrainConfig:
    """Every PPO hyperparameter is a field here. Most likely to change: ``total_timesteps``, ``room``,
    ``output_dir``, ``export_dir``, ``num_envs``, ``seed``.

    The training objective is the env's reward (the paper's terms and weights, unchanged) with two
    additions applied by ``TrainingReward`` on the training envs only. Measured in Room A (discounted
    returns of scripted behaviours; ``tests/test_expert_train.py`` re-measures them):

    * The paper's facing term ``5 (exp(<h, g>) - 1)`` is *positive* (up to 0.286 per step after the
      2/60 s scaling), success is a one-off +6.67 and timeouts are bootstrapped truncations. Driving to
      1.7 m of the TV and waiting there, facing it, is worth 18.8 at gamma 0.99 against 8.2 for driving
      in. Below gamma ~0.97 success wins near the goal, but the same term then makes waiting *behind*
      furniture, facing the goal, the optimum (PPO at gamma 0.96 timed out on 6 of 18 goals that way).
      ``subtract_max_facing`` subtracts the term's maximum every step, so every per-step reward but
      progress is <= 0, success is the only large positive, and gamma 0.99 (a horizon long enough to
      value a detour) is safe.
    * The paper's reward has no collision term: a hard collision only ends the episode, which is
      nearly free (driving into the coffee table on the way to the brown shelf out-returns a clean
      detour at every gamma below 0.99; PPO on the paper's reward reached SR 0.67, collisions 0.33,
      rising with training). ``collision_penalty`` makes a clean detour the optimum. It must also beat
      the time pressure the first change creates (every step costs up to 0.66, so a path's cost-to-go
      is at most 66 at gamma 0.99): with 50, PPO fine-tuning traded collision risk for speed (training
      success fell from 1.0 to 0.87 in 450 k steps, collisions rose to 13%); 200 leaves a wide margin.

    ``--subtract_max_facing false --collision_penalty 0`` trains on the paper's reward exactly.

    Warm start: with this objective PPO from scratch still learned detours slowly (SR 0.64, collisions
    0.36 after 1.25 M steps; the furniture-blocked goals need turning away from the goal, which the
    Gaussian exploration rarely finds). So by default the actor is first cloned from a geodesic planner
    on the occupancy grid (``planner.py``; SR 1.0 in both rooms) and the critic regressed on the
    planner episodes' returns, then PPO fine-tunes on the 159-d state. ``--warm_start_episodes_per_goal
    0`` trains from scratch.
    """

    # --- task
    room: str = "room_a"  # room name or spec path (recorders/sim/rooms)
    env_overrides: dict[str, Any] = field(default_factory=dict)  # EnvConfig fields for the training env
    # --- training objective (training envs only; the env, its reward and all evaluation are unchanged)
    subtract_max_facing: bool = True  # subtract the facing term's maximum, 5 (e - 1) dt = 0.286, every step
    collision_penalty: float = 200.0  # subtracted on the step that ends in a hard collision
    #   Both off (false, 0) trains on the paper's reward exactly; see the class docstring for why not.
    # --- warm start: behaviour cloning of a geodesic planner (privileged: world pose + occupancy map)
    warm_start_episodes_per_goal: int = 24  # planner episodes per goal (0: PPO from scratch)
    warm_start_noise: float = 0.3  # std of the Gaussian noise on executed planner actions (labels are clean)
    warm_start_epochs: int = 30  # BC epochs (actor: MSE to planner actions; critic: MSE to returns)
    warm_start_clearance: float = 0.17  # m the planner keeps from obstacles beyond the robot radius
    # --- run
    total_timesteps: int = 500_000  # env steps over all parallel envs (PPO after the warm start)
    num_envs: int = 16  # parallel envs (paper: N_env = 16)
    vec_env: str = "dummy"  # "dummy" (one process) or "subproc" (one process per env)
    seed: int = 0  # seeds torch, numpy and the envs (env i gets seed + i): a fixed seed reproduces a run
    torch_threads: int = 1  # CPU threads for torch; the env is single-threaded
    device: str = "cpu"  # small MLPs run faster on CPU than on GPU in SB3
    # --- PPO (SB3 names)
    learning_rate: float = 3e-5  # Adam step size, linearly decayed to lr_final_fraction of it (small: fine-tuning)
    lr_final_fraction: float = 0.1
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
    eval_episodes_per_goal: int = 5  # deterministic episodes per goal during training (seeds 12345 + i)
    final_eval_episodes_per_goal: int = 30  # for the shipped card (paper: 30 per goal)
    final_eval_rooms: tuple[str, ...] = ("room_a", "room_b")
    output_dir: Path = Path("outputs/expert/room_a")
    export_dir: Path | None = None  # copy the final expert + card here (e.g. recorders/expert/checkpoints/room_a)
    export: str = "best"  # which expert to export: "best" (eval SR, then SPL) or "final"
    resume: bool = False  # continue from output_dir/checkpoints/latest
    export_only: bool = False  # skip training: evaluate output_dir/expert_<export> and copy it to export_dir
    progress_bar: bool = True


def _config_dict(cfg: TrainConfig) -> dict[str, Any]:
    return json.loads(json.dumps(asdict(cfg), default=str))


def _expert_config(cfg: TrainConfig, cb: Any, metrics: dict[str, float]) -> dict[str, Any]:
    from recorders.sim import EnvConfig

    from .checkpoint import git_commit

    env_config = EnvConfig(room=cfg.room).with_overrides(**cfg.env_overrides)
    return {
        "env_config": asdict(env_config),
        "action_scale": env_config.action_scale,
        "training": {
            "command": shlex.join(["lcla-train-expert", *sys.argv[1:]]) if sys.argv else "",
            "git_commit": git_commit(),
            "algorithm": "PPO (stable-baselines3)",
            "config": _config_dict(cfg),
            "num_timesteps": int(cb.model.num_timesteps),
            "wall_seconds": round(time.time() - cb.started, 1),
        },
        "training_eval": metrics,
    }


class TrainingReward(gym.Wrapper):
    """The training objective: the env's reward, minus ``step_offset`` every step, minus
    ``collision_penalty`` on the step that ends an episode in a hard collision. Both are logged in
    ``info`` (``reward_step_offset``, ``reward_collision_penalty``); the env itself is untouched."""

    def __init__(self, env: gym.Env, step_offset: float, collision_penalty: float):
        super().__init__(env)
        self.step_offset, self.collision_penalty = float(step_offset), float(collision_penalty)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        reward -= self.step_offset
        info["reward_step_offset"] = -self.step_offset
        if info.get("collision"):
            reward -= self.collision_penalty
            info["reward_collision_penalty"] = -self.collision_penalty
        return obs, reward, terminated, truncated, info


def max_facing_reward(env_config) -> float:
    """The facing term's largest value per step, ``lambda_face (e - 1)`` (times dt if the env scales)."""
    r = env_config.reward
    return r.facing_weight * (math.e - 1.0) * (env_config.control_dt if env_config.reward_scale_by_dt else 1.0)


def wrap_training_reward(cfg: TrainConfig, env: gym.Env) -> gym.Env:
    offset = max_facing_reward(env.unwrapped.config) if cfg.subtract_max_facing else 0.0
    return TrainingReward(env, offset, cfg.collision_penalty) if offset or cfg.collision_penalty else env


def make_training_env(cfg: TrainConfig) -> Any:
    """SB3 ``VecMonitor`` over ``num_envs`` training envs (each wrapped in ``TrainingReward``)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    from recorders.sim import make_env

    def factory(rank: int):
        def _make():
            env = wrap_training_reward(cfg, make_env(cfg.room, **cfg.env_overrides))
            env.action_space.seed(cfg.seed + rank)
            return env
        return _make

    fns = [factory(i) for i in range(cfg.num_envs)]
    if cfg.vec_env not in ("dummy", "subproc"):
        raise ValueError(f"TrainConfig.vec_env: expected 'dummy' or 'subproc', found {cfg.vec_env!r}")
    venv = DummyVecEnv(fns) if cfg.vec_env == "dummy" else SubprocVecEnv(fns, start_method="spawn")
    cfg.output_dir.mkdir(parents=True, exist_ok=True)
    return VecMonitor(venv, str(cfg.output_dir / "monitor.csv"), info_keywords=("is_success", "collision"))


def train(cfg: TrainConfig) -> Path:
    """Run PPO per ``cfg``; returns the directory of the chosen expert (``output_dir/expert_<export>``)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import configure

    from .callback import TrainingCallback
    from .checkpoint import actor_from_sb3_policy, save_expert
    from .network import FrozenExpert
    from .sb3_io import load_training_state, policy_kwargs

    torch.set_num_threads(cfg.torch_threads)
    started = time.time()
    venv = make_training_env(cfg)
    lr0, lr1 = cfg.learning_rate, cfg.learning_rate * cfg.lr_final_fraction
    model = PPO(
        "MlpPolicy", venv, learning_rate=lambda progress: lr1 + (lr0 - lr1) * progress,
        n_steps=cfg.n_steps, batch_size=cfg.batch_size, n_epochs=cfg.n_epochs, gamma=cfg.gamma,
        gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range, ent_coef=cfg.ent_coef, vf_coef=cfg.vf_coef,
        max_grad_norm=cfg.max_grad_norm, target_kl=cfg.target_kl,
        policy_kwargs=policy_kwargs(tuple(cfg.critic_dims), cfg.log_std_init, cfg.ortho_init),
        seed=cfg.seed, device=cfg.device, verbose=0,
    )
    best: dict[str, Any] = {}
    if cfg.warm_start_episodes_per_goal > 0 and not cfg.resume:
        from .planner import collect_demonstrations, warm_start

        demos = collect_demonstrations(cfg.room, cfg.warm_start_episodes_per_goal, cfg.warm_start_noise,
                                       cfg.seed + 50_000, lambda env: wrap_training_reward(cfg, env), cfg.gamma,
                                       cfg.env_overrides, clearance=cfg.warm_start_clearance)
        warm_start(model.policy, demos, cfg.warm_start_epochs, cfg.seed)
    if cfg.resume:
        state = load_training_state(model, cfg.output_dir / "checkpoints" / "latest")
        best.update(state.get("best") or {})
        started -= float(state.get("wall_seconds", 0.0))
        print(f"[train] resumed at {model.num_timesteps} steps from {cfg.output_dir / 'checkpoints/latest'}")
    model.set_logger(configure(str(cfg.output_dir), ["csv", "tensorboard"] if _has_tb() else ["csv"]))
    callback = TrainingCallback(cfg, started, best)
    remaining = max(0, cfg.total_timesteps - model.num_timesteps)
    model.learn(total_timesteps=remaining, callback=callback, reset_num_timesteps=not cfg.resume)
    final = callback.evaluate_and_checkpoint()
    final_expert = FrozenExpert(actor_from_sb3_policy(model.policy))
    save_expert(final_expert, cfg.output_dir / "expert_final", _expert_config(cfg, callback, final))
    venv.close()
    chosen = cfg.output_dir / ("expert_best" if cfg.export == "best" else "expert_final")
    print(f"[train] done: {model.num_timesteps} steps in {(time.time() - started) / 60:.1f} min; "
          f"best {best}; exporting {chosen}")
    if cfg.export_dir is not None:
        export(cfg, chosen, Path(cfg.export_dir))
    return chosen


def export(cfg: TrainConfig, source: Path, target: Path) -> None:
    """Evaluate ``source`` with ``final_eval_episodes_per_goal`` per goal and copy it + a card to ``target``."""
    from .card import write_card
    from .checkpoint import CONFIG_NAME, WEIGHTS_NAME, load_expert

    expert = load_expert(source)
    evaluation: dict[str, Any] = {}
    for room in cfg.final_eval_rooms:
        t0 = time.time()
        result = evaluate_policy(expert.act, room, cfg.final_eval_episodes_per_goal, progress=cfg.progress_bar)
        evaluation[room] = {**result.to_dict(), "eval_seconds": round(time.time() - t0, 1)}
        print(f"[export] {room}\n{result.table()}")
    target.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(source / WEIGHTS_NAME, target / WEIGHTS_NAME)
    config = json.loads((source / CONFIG_NAME).read_text())
    config["evaluation"] = evaluation
    config["export_command"] = shlex.join(["lcla-train-expert", *sys.argv[1:]]) if sys.argv else ""
    (target / CONFIG_NAME).write_text(json.dumps(config, indent=2, sort_keys=True) + "\n")
    write_card(target)


def _has_tb() -> bool:
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        return False
    return True


def main(argv: list[str] | None = None) -> None:
    cfg = draccus.parse(config_class=TrainConfig, args=argv)
    if cfg.export_only:
        if cfg.export_dir is None:
            raise SystemExit("--export_only true needs --export_dir")
        import torch

        torch.set_num_threads(cfg.torch_threads)
        export(cfg, cfg.output_dir / f"expert_{cfg.export}", Path(cfg.export_dir))
        return
    train(cfg)


if __name__ == "__main__":
    main()
