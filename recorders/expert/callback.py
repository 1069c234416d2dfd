"""The training callback: progress bar, periodic evaluation (SR, SPL, collisions) into SB3's logger,
and checkpoints (``latest`` always, ``best`` when a PPO checkpoint beats the previous best)."""

from __future__ import annotations

import logging
import sys
import time
from dataclasses import replace
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

from .checkpoint import actor_from_sb3_policy, save_expert
from .evaluate import evaluate_policy
from .network import FrozenExpert
from .sb3_io import save_training_state
from .train_config import TrainConfig, config_dict, expert_config

logger = logging.getLogger(__name__)


class TrainingCallback(BaseCallback):
    """Progress bar, periodic evaluation (SR, SPL, collisions) into SB3's logger, checkpoints."""

    def __init__(self, cfg: TrainConfig, started: float, best: dict[str, Any]):
        super().__init__()
        self.cfg, self.started, self.best = cfg, started, best
        self.next_eval = cfg.eval_every
        self.bar = None

    def _on_training_start(self) -> None:
        self.next_eval = (self.model.num_timesteps // self.cfg.eval_every + 1) * self.cfg.eval_every
        if self.cfg.progress_bar:
            from tqdm import tqdm

            self.bar = tqdm(
                total=self.cfg.total_timesteps,
                initial=self.model.num_timesteps,
                unit="step",
                desc="ppo",
                mininterval=1.0 if sys.stderr.isatty() else 30.0,
                smoothing=0.05,
            )
        if self.model.num_timesteps == 0 and self.cfg.warm_start.episodes_per_goal > 0:
            self.evaluate_and_checkpoint(candidate=False)  # the cloned actor, before any PPO update

    def _on_step(self) -> bool:
        if self.bar is not None:
            self.bar.update(self.training_env.num_envs)
        if self.model.num_timesteps >= self.next_eval:
            self.next_eval += self.cfg.eval_every
            self.evaluate_and_checkpoint()
        return True

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()

    def evaluate_and_checkpoint(self, candidate: bool = True) -> dict[str, float]:
        """Evaluate the current actor, log it, save ``latest``; and ``best`` when ``candidate`` and better."""
        cfg = self.cfg
        expert = FrozenExpert(actor_from_sb3_policy(self.model.policy))
        keys = ("success_rate", "spl", "collision_rate", "timeout_rate")
        per_room = {}
        for room in cfg.eval_rooms or (cfg.env.room,):
            result = evaluate_policy(
                expert.act,
                replace(cfg.env, room=room, domain_randomization=False),
                cfg.eval_episodes_per_goal,
                seed=12_345,
            )
            per_room[room] = {k: result.overall[k] for k in keys}
            for k in keys:
                self.logger.record(f"eval_{room.replace(':', '_')}/{k}", per_room[room][k])
        metrics = {k: float(sum(m[k] for m in per_room.values()) / len(per_room)) for k in keys}  # room mean
        for k, v in metrics.items():
            self.logger.record(f"eval/{k}", v)
        self.logger.record("time/wall_minutes", (time.time() - self.started) / 60)
        if self.bar is not None:
            self.bar.write(
                f"[eval @ {self.model.num_timesteps}] SR {metrics['success_rate']:.3f} "
                f"SPL {metrics['spl']:.3f} coll {metrics['collision_rate']:.3f} "
                + " ".join(f"{r}: {m['success_rate']:.3f}" for r, m in per_room.items())
            )
        logger.info("eval @ %d: %s", self.model.num_timesteps, per_room)
        ckpt = cfg.output_dir / "checkpoints"
        extra = {
            "config": config_dict(cfg),
            "eval": metrics,
            "wall_seconds": time.time() - self.started,
            "best": self.best,
        }
        key = (metrics["success_rate"], metrics["spl"])
        if candidate and (not self.best or key >= (self.best["success_rate"], self.best["spl"])):
            self.best.clear()
            self.best.update(metrics, num_timesteps=int(self.model.num_timesteps))
            save_training_state(self.model, ckpt / "best", extra)
            save_expert(
                expert,
                cfg.output_dir / "expert_best",
                expert_config(cfg, self.model.num_timesteps, time.time() - self.started, metrics),
            )
        save_training_state(self.model, ckpt / "latest", extra)
        return metrics
