"""Stock LeRobot policies (ACT, diffusion, ... trained with ``lerobot-train`` on an lcla recording) as ``lcla-eval``
baselines.

``load_agent`` hands a checkpoint whose ``config.json`` names a policy type other than lcla's own (lclaa, pela,
lcbc) to ``StockPolicyAgent``: the policy and its saved pre/post-processor pipelines are loaded with lerobot's
own loaders, and every step goes the way ``lerobot-eval`` goes it (``recorders.sim.lerobot_env``): the env's
camera and proprioception through ``lerobot.envs.utils.preprocess_observation`` (``observation.images.ego``,
``observation.state``; ``observation.environment_state`` too, for a policy trained on it), the prompt as
``task``, then ``preprocessor -> policy.select_action -> postprocessor``.

Not batched: ``select_action`` keeps per-episode state (ACT's action queue, diffusion's observation history)
that lerobot resets once per rollout, so ``evaluate_agent`` plays a stock agent's episodes one at a time with
``reset()`` before each (``one_episode_at_a_time``) and torch seeded with the job's seed. Same jobs, seeds, prompts
and metrics as every other row.

Before anything is loaded, ``models.eval.checkpoints.check_policy`` checks the checkpoint, and that its processor
pipelines name registered LeRobot steps only (a processor JSON may name any importable class).

Timed stages: ``backbone`` is the policy's vision backbone (forward hooks on its ``backbone`` modules),
``adapter`` the rest of preprocessing and ``select_action``, ``head`` the postprocessor (unnormalising the
action). With action chunking the model runs once every ``n_action_steps`` steps, so per-step ms are averages.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from lcla_data import schema
from recorders.agents import Observation, StageTimer

from .checkpoints import LCLA_TYPES, STOCK_PREFIX, CheckedPolicy, check_policy

__all__ = ["LCLA_TYPES", "STOCK_PREFIX", "STOCK_SUFFIX", "StockPolicyAgent", "run_one_at_a_time", "stock_label"]

STOCK_SUFFIX = " (stock LeRobot)"  # what marks their rows in the main table


def stock_label(key: str) -> str | None:
    """The main table's label of a stock row (``stock_act`` -> ``ACT (stock LeRobot)``), None for other rows."""
    if not key.startswith(STOCK_PREFIX):
        return None
    name = key[len(STOCK_PREFIX) :]
    return (name.upper() if len(name) <= 4 else name.capitalize()) + STOCK_SUFFIX


class StockPolicyAgent:
    """A stock LeRobot policy from its ``pretrained_model`` directory, driven as ``lerobot-eval`` drives it."""

    uses_images = True
    one_episode_at_a_time = True  # select_action keeps per-episode state (see the module docstring)

    def __init__(self, policy: Any, preprocessor: Any, postprocessor: Any, name: str | None = None):
        import torch

        self.policy = policy.eval()
        self.preprocessor, self.postprocessor = preprocessor, postprocessor
        self.name = name or STOCK_PREFIX + policy.config.type
        self.timer = StageTimer()
        self._torch = torch
        features = policy.config.input_features
        self.image_keys = [k for k, f in features.items() if f.type.name == "VISUAL"]
        known = {schema.image_key(), schema.ROBOT_STATE, schema.STATE}
        unknown = sorted(set(features) - known)
        if unknown:
            raise ValueError(
                f"{policy.config.type} policy: input features {unknown} are not observed in lcla-eval; "
                f"expected some of {sorted(known)}"
            )
        # Trained on observation.environment_state: fed the simulator's privileged state here too (its row is marked).
        self.reads_privileged_state = schema.STATE in features
        self._backbone_seconds = 0.0
        self._backbone_t0 = 0.0
        # ACT's and diffusion's ResNet: timed through forward hooks, counted apart in parameter_counts.
        self._backbones = [m for n, m in policy.named_modules() if n.split(".")[-1] == "backbone"]
        for module in self._backbones:
            module.register_forward_pre_hook(self._backbone_start)
            module.register_forward_hook(self._backbone_end)

    def _backbone_start(self, *_: Any) -> None:
        self._backbone_t0 = time.perf_counter()

    def _backbone_end(self, *_: Any) -> None:
        self._backbone_seconds += time.perf_counter() - self._backbone_t0

    @classmethod
    def from_pretrained(
        cls, path: str | Path, device: str = "cpu", checked: CheckedPolicy | None = None
    ) -> StockPolicyAgent:
        """Policy and processors as ``lerobot-eval --policy.path=<path>`` loads them, on ``device``, after
        ``models.eval.checkpoints.check_policy`` (or the ``CheckedPolicy`` it already gave): its processor steps
        are registered LeRobot steps, nothing else is imported."""
        from lerobot.policies.factory import get_policy_class, make_pre_post_processors

        checked = checked or check_policy(str(path), device)
        if checked.kind != "stock":
            raise ValueError(f"{checked.path}: a {checked.kind} policy; expected a stock LeRobot checkpoint")
        config, path = checked.config, checked.directory
        config.pretrained_path, config.device = path, device
        policy = get_policy_class(config.type).from_pretrained(path, config=config)
        preprocessor, postprocessor = make_pre_post_processors(
            policy_cfg=config,
            pretrained_path=str(path),
            preprocessor_overrides={"device_processor": {"device": device}},
        )
        return cls(policy.to(device), preprocessor, postprocessor)

    def check_image_size(self, image_size: tuple[int, int]) -> None:
        """The env must render what the policy was trained on (a size mismatch would run, just wrongly)."""
        for key in self.image_keys:
            expected = tuple(self.policy.config.input_features[key].shape[1:])
            if expected != tuple(image_size):
                raise ValueError(
                    f"env.image_size: {self.name} was trained on {key} at {list(expected)}, the env "
                    f"renders {list(image_size)}; pass --env.image_size='{list(expected)}'"
                )

    def reset(self) -> None:
        self.policy.reset()

    def act(self, obs: Observation) -> np.ndarray:
        from lerobot.envs.utils import preprocess_observation

        torch = self._torch
        t0 = time.perf_counter()
        self._backbone_seconds = 0.0
        raw = {
            "pixels": {schema.DEFAULT_CAMERA: obs.images},
            "environment_state": obs.states,
            "agent_pos": obs.states[:, schema.robot_state_indices()],
        }
        batch = {k: v for k, v in preprocess_observation(raw).items() if k in self.policy.config.input_features}
        batch["task"] = list(obs.prompts)
        with torch.inference_mode():
            action = self.policy.select_action(self.preprocessor(batch))
            t1 = time.perf_counter()
            action = self.postprocessor(action)
        t2 = time.perf_counter()
        timer = self.timer
        timer.seconds["backbone"] += self._backbone_seconds
        timer.seconds["adapter"] += t1 - t0 - self._backbone_seconds
        timer.seconds["head"] += t2 - t1
        timer.calls += 1
        timer.rows += len(obs.prompts)
        return action.float().cpu().numpy().reshape(len(obs.prompts), schema.ACTION_DIM)

    def analyse(self, obs: Observation) -> list[dict[str, np.ndarray]]:
        return [{} for _ in obs.prompts]

    def parameter_counts(self) -> dict[str, int]:
        total = sum(p.numel() for p in self.policy.parameters())
        backbone = sum(p.numel() for m in self._backbones for p in m.parameters())
        # "adapter" is everything but the vision backbone here (a stock policy trains all of it).
        return {"adapter": total - backbone, "backbone": backbone, "total": total}


def run_one_at_a_time(
    agent: StockPolicyAgent,
    jobs: list,
    env_config: Any,
    trace: Any = None,
    progress: bool = False,
    on_record: Any = None,
) -> list[dict[str, Any]]:
    """``run_episodes`` one job at a time (one env, ``agent.reset()`` before each episode), in job order. torch's
    generator is seeded with the job's seed before each episode, so a policy that samples (diffusion's noise) plays
    every job the same way however many ran before it (what ``lcla-eval --resume`` relies on).
    ``on_record(position, record)`` as ``run_episodes`` calls it."""
    from recorders.runner import run_episodes  # lazy: mujoco

    torch = agent._torch
    agent.check_image_size(env_config.image_size)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), desc=f"eval {agent.name} {env_config.room}", unit="ep")
    records = []
    for position, job in enumerate(jobs):
        torch.manual_seed(job.seed)
        records += run_episodes(agent, [job], env_config, 1, trace=trace)
        if on_record is not None:
            on_record(position, records[-1])
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return records
