"""``lerobot-eval --env.type=lcla_nav`` runs an lcla policy in the lcla world, found through the plugin shim."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_lerobot_eval_runs_a_policy_on_lcla_nav(tmp_path, policy_checkpoints):
    out = tmp_path / "lerobot_eval"
    env = {**os.environ, "PYTHONPATH": str(REPO), "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl"}
    command = [
        str(Path(sys.executable).with_name("lerobot-eval")),
        "--env.type=lcla_nav",
        "--env.task=room_b",
        "--env.episode_length=8",
        "--env.image_height=64",
        "--env.image_width=64",
        f"--policy.path={policy_checkpoints['lclaa']}",
        "--policy.device=cpu",
        "--eval.n_episodes=1",
        "--eval.batch_size=1",
        f"--output_dir={out}",
    ]
    run = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    info = json.loads((out / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 1 and info["overall"]["pc_success"] == 0.0  # 8 steps cannot reach
    assert Path(info["overall"]["video_paths"][0]).stat().st_size > 0  # render() gave RGB frames


def test_lcla_nav_env_speaks_lerobots_layout():
    import gymnasium as gym

    from recorders.sim.lerobot_env import LclaNavEnvConfig

    cfg = LclaNavEnvConfig(task="room_a", episode_length=5, image_height=32, image_width=32)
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
