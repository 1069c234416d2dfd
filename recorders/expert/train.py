"""``lcla-train-expert``: PPO (Stable-Baselines3) for the privileged expert on the vectorised env.

    lcla-train-expert --output_dir outputs/expert/mine --export_dir outputs/expert/mine_export

(the defaults train in the env's default world with random starts; each shipped expert's card gives the command
that made it). Writes under ``output_dir``: ``progress.csv``
and TensorBoard events (SB3's logger: losses, rollout returns and success, ``eval/*``),
``monitor.csv`` (one row per episode), ``checkpoints/latest`` and ``checkpoints/best`` (training
state for ``--resume true``: safetensors + JSON, no pickles), and ``expert_best/``, ``expert_final/``
(frozen experts in the format ``load_expert`` reads). With ``export_dir`` the chosen expert is
evaluated (``final_eval_*``) and copied there with a ``README.md`` card; ``--export_only true`` does
only that, for an existing ``output_dir``.
"""

from __future__ import annotations

import json
import logging
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from lcla_data.cli import check_choices, run_cli
from lcla_data.files import read_json
from recorders.sim import make_env

from .checkpoint_config import ExpertCheckpointError, check_observation_env
from .dagger import build_labelling_envs, run_dagger, validate_dagger
from .evaluate import evaluate_policy
from .hyperparameters import renamed_flags
from .objective import wrap_training_reward
from .room_pool import RoomPoolEnv, split_rooms, training_rooms
from .spec import CONFIG_NAME, WEIGHTS_NAME
from .train_config import TrainConfig, command_line, expert_config, run_commit

logger = logging.getLogger(__name__)

# torch and stable-baselines3 are imported inside the functions that need them, so `--help` is fast.


def make_training_env(cfg: TrainConfig) -> Any:
    """SB3 ``VecMonitor`` over ``num_envs`` training envs (each wrapped in ``TrainingReward``). With
    ``procedural_rooms`` the envs are ``RoomPoolEnv``s: ``base_room_envs`` of them run ``env.room``, the
    others share the procedural rooms (each room in one env)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    rooms = training_rooms(cfg.env.room, cfg.procedural_rooms, cfg.procedural_seed)
    per_env = split_rooms(rooms, cfg.num_envs, cfg.base_room_envs)

    def factory(rank: int):
        def _make():
            if len(rooms) == 1:
                env = wrap_training_reward(cfg, make_env(cfg.env))
            else:
                env = RoomPoolEnv(per_env[rank], cfg.env, lambda e: wrap_training_reward(cfg, e))
            env.action_space.seed(cfg.seed + rank)
            return env

        return _make

    fns = [factory(i) for i in range(cfg.num_envs)]
    venv = DummyVecEnv(fns) if cfg.vec_env == "dummy" else SubprocVecEnv(fns, start_method="spawn")
    cfg.output_dir.mkdir(parents=True, exist_ok=True)
    return VecMonitor(venv, str(cfg.output_dir / "monitor.csv"), info_keywords=("is_success", "collision"))


def collect_warm_start(cfg: TrainConfig, built: list[tuple[str, Any, Any]] | None = None) -> dict:
    """Planner demonstrations over the training rooms (``env.room``: ``warm_start.episodes_per_goal`` per
    goal; each procedural room: ``warm_start.episodes_per_goal_procedural``), concatenated. ``built``: the
    rooms' envs and planners (``dagger.build_labelling_envs``), else each room is built here."""
    import numpy as np

    from .planner import collect_demonstrations  # lazy: torch

    warm = cfg.warm_start
    parts = []
    for k, room in enumerate(training_rooms(cfg.env.room, cfg.procedural_rooms, cfg.procedural_seed)):
        episodes = warm.episodes_per_goal if k == 0 else warm.episodes_per_goal_procedural
        if episodes > 0:
            parts.append(
                collect_demonstrations(
                    cfg.env.with_overrides(room=room),
                    episodes,
                    warm.noise,
                    cfg.seed + 50_000 + 1000 * k,
                    lambda env: wrap_training_reward(cfg, env),
                    cfg.ppo.gamma,
                    clearance=warm.clearance,
                    label_clip=warm.label_clip,
                    built=None if built is None else built[k][1:],
                )
            )
    demos = {key: np.concatenate([p[key] for p in parts]) for key in ("obs", "actions", "returns")}
    weights = [len(p["obs"]) for p in parts]
    demos["success_rate"] = np.float32(np.average([p["success_rate"] for p in parts], weights=weights))
    logger.info(
        "warm start: %d rooms, %d samples, planner success %.3f", len(parts), len(demos["obs"]), demos["success_rate"]
    )
    return demos


def train(cfg: TrainConfig) -> Path:
    """Run PPO per ``cfg``; returns the directory of the chosen expert (``output_dir/expert_<export>``)."""
    check_choices(cfg)
    validate_dagger(cfg)
    run_commit()  # the commit of the code this run starts with, stored in every checkpoint it writes
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import configure

    from .callback import TrainingCallback  # lazy: stable_baselines3
    from .checkpoint import actor_from_sb3_policy, save_expert  # lazy: torch
    from .network import FrozenExpert  # lazy: torch
    from .sb3_io import load_training_state, policy_kwargs  # lazy: stable_baselines3

    torch.set_num_threads(cfg.torch_threads)
    started = time.time()
    venv = make_training_env(cfg)
    ppo = cfg.ppo
    lr0, lr1 = ppo.learning_rate, ppo.learning_rate * ppo.lr_final_fraction
    model = PPO(
        "MlpPolicy",
        venv,
        learning_rate=lambda progress: lr1 + (lr0 - lr1) * progress,
        n_steps=ppo.n_steps,
        batch_size=ppo.batch_size,
        n_epochs=ppo.n_epochs,
        gamma=ppo.gamma,
        gae_lambda=ppo.gae_lambda,
        clip_range=ppo.clip_range,
        ent_coef=ppo.ent_coef,
        vf_coef=ppo.vf_coef,
        max_grad_norm=ppo.max_grad_norm,
        target_kl=ppo.target_kl,
        policy_kwargs=policy_kwargs(tuple(ppo.critic_dims), ppo.log_std_init, ppo.ortho_init),
        seed=cfg.seed,
        device=cfg.device,
        verbose=0,
    )
    best: dict[str, Any] = {}
    if cfg.warm_start.episodes_per_goal > 0 and not cfg.resume:
        from .planner import warm_start  # lazy: torch

        built = build_labelling_envs(cfg) if cfg.warm_start.method == "dagger" else None
        demos = collect_warm_start(cfg, built)
        warm_start(model.policy, demos, cfg.warm_start.epochs, cfg.seed)
        if built is not None:
            run_dagger(cfg, model.policy, demos, built, started)
            for _, env, _ in built:
                env.close()
    if cfg.resume:
        state = load_training_state(model, cfg.output_dir / "checkpoints" / "latest")
        best.update(state.get("best") or {})
        started -= float(state.get("wall_seconds", 0.0))
        logger.info("resumed at %d steps from %s", model.num_timesteps, cfg.output_dir / "checkpoints" / "latest")
    model.set_logger(configure(str(cfg.output_dir), ["csv", "tensorboard"] if _has_tb() else ["csv"]))
    callback = TrainingCallback(cfg, started, best)
    remaining = max(0, cfg.total_timesteps - model.num_timesteps)
    model.learn(total_timesteps=remaining, callback=callback, reset_num_timesteps=not cfg.resume)
    final = callback.evaluate_and_checkpoint()
    final_expert = FrozenExpert(actor_from_sb3_policy(model.policy))
    save_expert(
        final_expert,
        cfg.output_dir / "expert_final",
        expert_config(cfg, model.num_timesteps, time.time() - started, final),
    )
    venv.close()
    chosen = cfg.output_dir / ("expert_best" if cfg.export == "best" else "expert_final")
    logger.info(
        "done: %d steps in %.1f min; best %s; exporting %s",
        model.num_timesteps,
        (time.time() - started) / 60,
        best,
        chosen,
    )
    if cfg.export_dir is not None:
        export(cfg, chosen, Path(cfg.export_dir))
    return chosen


def export(cfg: TrainConfig, source: Path, target: Path) -> None:
    """Evaluate ``source`` with ``final_eval_episodes_per_goal`` per goal and copy it + a card to ``target``. Each
    room is evaluated from its fixed start (the appendix's protocol) in the world the expert was trained in
    (``cfg.env``'s physics and observation fields, no colour randomisation)."""
    from hub_cards.expert import write_card  # lazy: upward (UPWARD_EXCEPTIONS)

    from .checkpoint import load_expert  # lazy: torch

    expert = load_expert(source)
    evaluation: dict[str, Any] = {}
    for room in cfg.final_eval_rooms:
        t0 = time.time()
        env = cfg.env.with_overrides(room=room, start="fixed", domain_randomization=False)
        check_observation_env(expert, env)
        result = evaluate_policy(expert.act, env, cfg.final_eval_episodes_per_goal, progress=cfg.progress_bar)
        evaluation[room] = {**result.to_dict(), "eval_seconds": round(time.time() - t0, 1)}
        logger.info("export: %s\n%s", room, result.table())
    target.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(source / WEIGHTS_NAME, target / WEIGHTS_NAME)
    config = read_json(source / CONFIG_NAME, "expert checkpoint config", ExpertCheckpointError)
    config["evaluation"] = evaluation
    config["export_command"] = command_line()
    (target / CONFIG_NAME).write_text(json.dumps(config, indent=2, sort_keys=True) + "\n")
    write_card(target)


def _has_tb() -> bool:
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        return False
    return True


def run(cfg: TrainConfig) -> Path:
    """Train (and export), or with ``export_only`` only export ``output_dir/expert_<export>``."""
    if not cfg.export_only:
        return train(cfg)
    if cfg.export_dir is None:
        raise ValueError("export_only: --export_only true needs --export_dir (where to copy the expert)")
    source = cfg.output_dir / f"expert_{cfg.export}"
    if not source.is_dir():
        raise FileNotFoundError(f"{source}: no trained expert to export (train into --output_dir first)")
    import torch

    torch.set_num_threads(cfg.torch_threads)
    export(cfg, source, Path(cfg.export_dir))
    return Path(cfg.export_dir)


def main(argv: list[str] | None = None) -> None:
    renamed = renamed_flags(list(sys.argv[1:] if argv is None else argv))
    if renamed:  # a flag of the flat form before the nesting: say its new name, as a bad flag ends (code 2)
        sys.stderr.write(f"lcla-train-expert: error: {renamed}\n")
        raise SystemExit(2)
    run_cli("train-expert", TrainConfig, run, argv)


if __name__ == "__main__":
    main()
