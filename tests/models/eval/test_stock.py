"""Stock LeRobot policies as baselines: a two-step ``lerobot-train`` ACT (``tiny_act``) evaluated by ``lcla-eval``
(its row in the main table, marked stock) and by ``lerobot-eval --env.type=lcla_nav``."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from eval_helpers import short_env
from stock_helpers import run_tool

from lcla_data import schema

REPO = Path(__file__).resolve().parents[3]


@pytest.mark.slow
@pytest.mark.e2e
def test_lcla_eval_writes_a_stock_act_row(tmp_path, tiny_act):
    from models.eval.evaluate import LclaEvalConfig, run_eval

    model, _ = tiny_act
    results = run_eval(
        LclaEvalConfig(
            policies=["expert", str(model)],
            episodes_per_goal=1,
            goals=["green_sofa"],
            env=short_env(12),
            output_dir=tmp_path,
            progress=False,
            rooms=["room_a"],
        )
    )
    lines = [json.loads(x) for x in (tmp_path / "main" / "episodes.jsonl").read_text().splitlines()]
    stock = [x for x in lines if x["policy"] == "stock_act"]
    expert = [x for x in lines if x["policy"] == "expert"]
    assert len(stock) == 1 and len(expert) == 1
    # The same job (goal, seed, prompt) as every other row, and a finished episode.
    assert (stock[0]["goal"], stock[0]["seed"], stock[0]["prompt"]) == (
        expert[0]["goal"],
        expert[0]["seed"],
        expert[0]["prompt"],
    )
    assert stock[0]["is_success"] + stock[0]["collision"] + stock[0]["timeout"] == 1.0
    assert 1 <= stock[0]["episode_steps"] <= 12
    row = results["protocols"]["paper"]["stock_act"]
    assert row["room_a"]["episodes"] == 1 and row["source"] == str(model)
    assert 0 < row["params"]["backbone"] < row["params"]["total"]  # ResNet-18 inside the whole ACT
    ms = row["inference_ms"]
    assert ms["total"] == pytest.approx(ms["backbone"] + ms["adapter"] + ms["head"]) and ms["backbone"] > 0
    table = (tmp_path / "main" / "table.md").read_text()
    ours, paper = table.split("**Paper")
    assert "| ACT (stock LeRobot) |" in ours
    assert "| ACT (stock LeRobot) | -- | -- | -- | -- | -- | -- | -- | -- |" in paper  # not in the paper
    assert "stock LeRobot baselines" in table


def test_a_stock_policy_needs_the_image_size_it_was_trained_on(tmp_path, stock_checkpoint):
    from dataclasses import replace

    from models.eval.evaluate import evaluate_agent, load_agent

    agent = load_agent(str(stock_checkpoint))  # the image size is in its saved config: no training step needed
    with pytest.raises(
        ValueError,
        match=r"env.image_size: stock_act was trained on observation.images.ego at "
        r"\[64, 64\], the env renders \[32, 32\]",
    ):
        evaluate_agent(agent, replace(short_env(5), image_size=(32, 32)), 1, 0, 1, goals=["green_sofa"])


@pytest.mark.slow
def test_lerobot_eval_runs_the_stock_act_on_lcla_nav(tmp_path, tiny_act):
    model, _ = tiny_act
    out = tmp_path / "lerobot_eval"
    run_tool(
        tmp_path,
        Path(sys.executable).with_name("lerobot-eval"),
        "--env.type=lcla_nav",
        "--env.task=room_a",
        "--env.sim.episode_seconds=0.3",  # 9 control steps
        "--env.sim.image_size=[64,64]",
        f"--policy.path={model}",
        "--policy.device=cpu",
        "--eval.n_episodes=1",
        "--eval.batch_size=1",
        f"--output_dir={out}",
        env={"PYTHONPATH": str(REPO), "MUJOCO_GL": "egl"},
    )
    info = json.loads((out / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 1 and info["overall"]["pc_success"] == 0.0  # 9 steps cannot reach
    assert Path(info["overall"]["video_paths"][0]).stat().st_size > 0


def test_lcla_nav_gives_observation_state():
    import gymnasium as gym
    from lerobot.envs.utils import env_to_policy_features, preprocess_observation

    from recorders.sim.lerobot_env import LclaNavEnvConfig, LeRobotEvalWorld

    cfg = LclaNavEnvConfig(task="room_a", sim=LeRobotEvalWorld(episode_seconds=3 / 30, image_size=(32, 32)))
    assert env_to_policy_features(cfg)[schema.ROBOT_STATE].shape == (len(schema.ROBOT_STATE_NAMES),)
    env = gym.make(cfg.gym_id, **cfg.gym_kwargs)
    obs, _ = env.reset(seed=0)
    for _ in range(2):
        obs, *_ = env.step([1.0, 1.0])
    batch = preprocess_observation(obs)  # what lerobot-eval hands the policy's preprocessor
    assert set(batch) == {schema.image_key(), schema.STATE, schema.ROBOT_STATE}
    state = batch[schema.ROBOT_STATE][0].numpy()
    assert state.tolist() == pytest.approx(obs["environment_state"][schema.robot_state_indices()].tolist())
    assert state[0] > 0  # driving forward: vel_x
    env.close()
