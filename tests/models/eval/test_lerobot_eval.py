"""``lerobot-eval --env.type=lcla_nav`` runs an lcla policy in the lcla world, found through the plugin shim."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[3]


@pytest.mark.slow
@pytest.mark.e2e
def test_lerobot_eval_runs_a_policy_on_lcla_nav(tmp_path, policy_checkpoints):
    out = tmp_path / "lerobot_eval"
    env = {**os.environ, "PYTHONPATH": str(REPO), "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl"}
    command = [
        str(Path(sys.executable).with_name("lerobot-eval")),
        "--env.type=lcla_nav",
        "--env.task=room_b",
        "--env.sim.episode_seconds=0.3",  # 9 control steps
        "--env.sim.image_size=[64,64]",
        "--env.sim.light_level=low",  # any EnvConfig field is a flag under --env.sim
        f"--policy.path={policy_checkpoints['lclaa']}",
        "--policy.device=cpu",
        "--eval.n_episodes=1",
        "--eval.batch_size=1",
        f"--output_dir={out}",
    ]
    run = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    info = json.loads((out / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 1 and info["overall"]["pc_success"] == 0.0  # 9 steps cannot reach
    assert Path(info["overall"]["video_paths"][0]).stat().st_size > 0  # render() gave RGB frames
    logged = run.stdout + run.stderr  # lerobot-eval logs its parsed config
    assert "'light_level': 'low'" in logged and "'domain_randomization': False" in logged


def test_lcla_nav_env_speaks_lerobots_layout():
    import gymnasium as gym

    from recorders.sim.lerobot_env import LclaNavEnvConfig, LeRobotEvalWorld

    cfg = LclaNavEnvConfig(task="room_a", sim=LeRobotEvalWorld(episode_seconds=5 / 30, image_size=(32, 32)))
    env = gym.make(cfg.gym_id, **cfg.gym_kwargs)
    obs, info = env.reset(seed=3)
    assert obs["pixels"]["ego"].shape == (32, 32, 3) and obs["pixels"]["ego"].dtype.name == "uint8"
    assert obs["environment_state"].shape == (159,) and info["is_success"] is False
    task = env.unwrapped.task_description
    assert task and task == env.unwrapped.task
    env.reset(seed=3)
    assert env.unwrapped.task_description == task  # the prompt follows the seed
    for _ in range(5):
        obs, _, term, trunc, info = env.step(env.action_space.sample() * 0)
    assert trunc and not term and "is_success" in info and env.render().shape == (32, 32, 3)
    env.close()


def test_lcla_nav_nests_the_env_config_so_every_env_field_is_a_flag():
    """``--env.sim.<field>`` sets any ``EnvConfig`` field, as lerobot-eval parses ``--env.*`` (draccus, the
    ``EnvConfig`` choice registry); a flag changes that field only, so colour randomisation stays off."""
    from dataclasses import make_dataclass

    import draccus
    import gymnasium as gym
    from lerobot.envs.configs import EnvConfig as LeRobotEnvConfig

    from recorders.sim.lerobot_env import LclaNavEnvConfig

    pipeline = make_dataclass("Pipeline", [("env", LeRobotEnvConfig)])  # lerobot-eval's EvalPipelineConfig.env

    def parse(*args: str) -> LclaNavEnvConfig:
        return draccus.parse(config_class=pipeline, args=["--env.type=lcla_nav", *args]).env

    cfg = parse(
        "--env.task=room_b",
        "--env.sim.light_level=low",
        "--env.sim.image_size=[32,48]",
        "--env.sim.reward.success_weight=100",
    )
    assert isinstance(cfg, LclaNavEnvConfig)
    assert (cfg.sim.room, cfg.sim.light_level, cfg.sim.image_size, cfg.sim.reward.success_weight) == (
        "room_b",
        "low",
        (32, 48),
        100.0,
    )
    assert cfg.sim.domain_randomization is False and cfg.sim.start == "fixed"
    assert cfg.features["pixels/ego"].shape == (32, 48, 3)
    assert cfg.gym_kwargs["max_episode_steps"] == 450  # 15 s at 30 Hz, the paper's cap
    env = gym.make(cfg.gym_id, **cfg.gym_kwargs)
    assert env.unwrapped.env.config == cfg.sim  # the world is the nested config, field for field
    env.close()
    assert parse("--env.sim.room=room_b").task == "room_b"  # --env.task's default: sim.room


def test_lcla_nav_refuses_two_rooms():
    from recorders.sim.lerobot_env import LclaNavEnvConfig, LeRobotEvalWorld

    with pytest.raises(ValueError, match=r"env.task: 'room_a' and env.sim.room: 'room_b' name two rooms"):
        LclaNavEnvConfig(task="room_a", sim=LeRobotEvalWorld(room="room_b"))
