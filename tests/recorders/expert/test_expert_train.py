"""A short PPO run end to end: logs, checkpoints, export, resume; and the evaluation code."""

import csv
import json
import shutil

import numpy as np
import pytest
from safetensors.torch import load_file

from recorders.episodes import EpisodeRun
from recorders.expert import load_expert
from recorders.expert.evaluate import evaluate_policy, scripted_policy
from recorders.expert.hyperparameters import PPOConfig, WarmStartConfig
from recorders.expert.train import TrainConfig, train
from recorders.sim import EnvConfig
from recorders.sim.controllers import steer, wrap_angle


def small_config(out, n_epochs: int = 2, **kw) -> TrainConfig:
    """A short run. Its episodes last 2 s (no cap on how far a random start lies): the run's evaluations (every
    Room A goal, twice during training and once at export) play the barely trained actor to its time limit, 60
    steps here where the default 15 s played 450 (half the run's time). No test here asserts an episode's length
    or outcome."""
    base = dict(
        env=EnvConfig(start="random", episode_seconds=2.0, start_max_path_fraction=None),
        total_timesteps=2048,
        num_envs=4,
        ppo=PPOConfig(n_steps=256, batch_size=256, n_epochs=n_epochs),
        eval_every=1024,
        eval_episodes_per_goal=1,
        final_eval_episodes_per_goal=1,
        final_eval_rooms=("room_a",),
        output_dir=out,
        progress_bar=False,
        seed=1,
        warm_start=WarmStartConfig(episodes_per_goal=0),
        procedural_rooms=0,
        eval_rooms=("room_a",),
    )
    base.update(kw)
    return TrainConfig(**base)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ppo")
    exported = out / "export"
    train(small_config(out / "run", export_dir=exported))
    return out / "run", exported


@pytest.mark.slow
def test_short_ppo_run_writes_a_loadable_expert_with_its_provenance(run):
    out, exported = run
    expert = load_expert(exported)
    assert expert.act(np.zeros((2, 159), np.float32)).shape == (2, 2)
    config = json.loads((exported / "config.json").read_text())
    assert config["training"]["num_timesteps"] >= 1024
    assert config["training"]["config"]["ppo"]["gamma"] == TrainConfig().ppo.gamma
    assert config["env_config"]["room"] == "room_a" and config["env_config"]["action_scale"] == 40.0
    assert set(config["evaluation"]) == {"room_a"}
    assert "success_rate" in config["evaluation"]["room_a"]["overall"]
    card = (exported / "README.md").read_text()  # the Hub card: YAML metadata, then the text
    assert card.startswith("---\n") and "\n# LCLA privileged expert: room_a\n" in card


@pytest.mark.slow
def test_short_ppo_run_logs_csv_with_eval_metrics_and_episodes(run):
    out, _ = run
    rows = list(csv.DictReader(open(out / "progress.csv")))
    assert int(rows[-1]["time/total_timesteps"]) == 2048
    assert any(row.get("eval/success_rate") not in (None, "") for row in rows)
    assert (out / "monitor.csv").is_file()


@pytest.mark.slow
def test_training_checkpoints_are_pickle_free_and_match_the_exported_actor(run):
    out, _ = run
    latest = out / "checkpoints" / "latest"
    assert sorted(p.name for p in latest.iterdir()) == [
        "optimizer.safetensors",
        "policy.safetensors",
        "trainer_state.json",
    ]
    policy = load_file(str(latest / "policy.safetensors"))
    final = load_file(str(out / "expert_final" / "model.safetensors"))
    assert np.array_equal(policy["action_net.weight"].numpy(), final["head.weight"].numpy())
    assert np.array_equal(policy["mlp_extractor.policy_net.0.weight"].numpy(), final["hidden.0.0.weight"].numpy())


@pytest.mark.slow
def test_resume_continues_from_the_latest_checkpoint(run, tmp_path):
    out, _ = run
    resumed = tmp_path / "resumed"
    shutil.copytree(out, resumed)
    train(small_config(resumed, total_timesteps=3072, resume=True))
    state = json.loads((resumed / "checkpoints" / "latest" / "trainer_state.json").read_text())
    assert state["num_timesteps"] == 3072


@pytest.mark.slow
def test_the_same_seed_reproduces_the_same_weights(tmp_path):
    for name in ("a", "b"):
        train(small_config(tmp_path / name, total_timesteps=1024, n_epochs=1, eval_every=10**9))
    a = load_file(str(tmp_path / "a" / "checkpoints" / "latest" / "policy.safetensors"))
    b = load_file(str(tmp_path / "b" / "checkpoints" / "latest" / "policy.safetensors"))
    assert sorted(a) == sorted(b)
    for name, tensor in a.items():
        assert np.array_equal(tensor.numpy(), b[name].numpy()), name


def test_scripted_controller_reaches_open_goals_and_hits_furniture_on_blocked_ones():
    result = evaluate_policy(scripted_policy, "room_a", episodes_per_goal=1, goals=["black_tv", "brown_shelf"])
    assert result.per_goal["black_tv"]["success_rate"] == 1.0
    assert result.per_goal["black_tv"]["spl"] > 0.95
    assert result.per_goal["brown_shelf"]["collision_rate"] == 1.0
    assert result.overall["episodes"] == 2


def _discounted(rewards, gamma: float, start: int = 0) -> float:
    return float(sum(r * gamma**k for k, r in enumerate(rewards[start:])))


def _drive(goal: str, waypoints=(), hover_inside: float | None = None, wrap: bool = False):
    """Heading controller through ``waypoints`` to the goal; with ``hover_inside`` stop (facing the goal)
    once closer than that. Returns the per-step rewards, the step it stopped at, and the last info."""
    from recorders.sim import make_env
    from recorders.sim.reward import TrainingReward, max_facing_reward

    env = make_env("room_a")
    if wrap:
        cfg = TrainConfig()
        env = TrainingReward(env, max_facing_reward(env.config.reward, env.config.reward_scale), cfg.collision_penalty)
    run = EpisodeRun(env, 0, goal)
    rewards, switch, todo = [], None, list(waypoints)
    while True:
        obs = run.state
        x, y, yaw = env.unwrapped.robot_pose()
        if todo and np.hypot(todo[0][0] - x, todo[0][1] - y) < 0.3:
            todo.pop(0)
        if hover_inside is not None and switch is None and np.hypot(obs[0], obs[1]) < hover_inside:
            switch = len(rewards)
        if switch is not None:
            action = np.zeros(2, np.float32)
        elif todo:
            action = steer(wrap_angle(np.arctan2(todo[0][1] - y, todo[0][0] - x) - yaw))
        else:
            action = scripted_policy(obs[None])[0]
        ended = run.step(action)
        rewards.append(run.reward)
        if ended:
            return rewards, switch, run.info


def test_paper_reward_at_gamma_099_pays_more_for_hovering_near_the_goal_than_succeeding():
    succeed, _, info = _drive("black_tv")
    hover, switch, info_h = _drive("black_tv", hover_inside=1.7)
    assert info["is_success"] and info_h["timeout"] and switch is not None
    tail = hover[-1] * 0.99 ** (len(hover) - switch) / (1 - 0.99)  # the truncation is bootstrapped
    assert _discounted(succeed, 0.99, switch) < _discounted(hover, 0.99, switch) + tail


def test_training_objective_pays_more_for_succeeding_than_hovering():
    gamma = TrainConfig().ppo.gamma
    succeed, _, _ = _drive("black_tv", wrap=True)
    hover, switch, _ = _drive("black_tv", hover_inside=1.7, wrap=True)
    tail = hover[-1] * gamma ** (len(hover) - switch) / (1 - gamma)
    assert hover[-1] < 0
    assert _discounted(succeed, gamma, switch) > _discounted(hover, gamma, switch) + tail


def test_paper_reward_prefers_crashing_into_the_coffee_table_and_the_training_objective_a_detour():
    crash, _, info_c = _drive("brown_shelf")
    detour, _, info_d = _drive("brown_shelf", waypoints=[(3.5, 0.9)])
    assert info_c["collision"] and info_d["is_success"] and not info_d["collision"]
    for gamma in (0.95, 0.97):
        assert _discounted(crash, gamma) > _discounted(detour, gamma)
    crash_w, _, _ = _drive("brown_shelf", wrap=True)
    detour_w, _, _ = _drive("brown_shelf", waypoints=[(3.5, 0.9)], wrap=True)
    gamma = TrainConfig().ppo.gamma
    assert _discounted(detour_w, gamma) > _discounted(crash_w, gamma)


def test_training_reward_wrapper_charges_the_offset_every_step_and_the_penalty_on_collision():
    from recorders.sim import make_env
    from recorders.sim.reward import TrainingReward, max_facing_reward

    raw = make_env("room_a")
    offset = max_facing_reward(raw.config.reward, raw.config.reward_scale)
    assert offset == pytest.approx(5 * (np.e - 1) * 2 / 60)
    wrapped = TrainingReward(make_env("room_a"), offset, 50.0)
    obs_r, _ = raw.reset(seed=0, options={"goal": "brown_shelf"})  # the coffee table is in the way
    wrapped.reset(seed=0, options={"goal": "brown_shelf"})
    while True:
        action = scripted_policy(obs_r[None])[0]
        obs_r, r_raw, term, trunc, info = raw.step(action)
        _, r_wrapped, *_, info_w = wrapped.step(action)
        if term or trunc:
            break
        assert r_wrapped == pytest.approx(r_raw - offset)
    assert info["collision"] and info_w["reward_collision_penalty"] == -50.0
    assert r_wrapped == pytest.approx(r_raw - offset - 50.0)


def _planner_episode(env, planner, goal: str, seed: int) -> dict:
    """One episode driven by ``planner`` (``EpisodeRun``, the one episode loop); its final ``info``."""
    run = EpisodeRun(env, seed, goal)
    while not run.step(planner.action()):
        pass
    return run.info


def test_geodesic_planner_detours_around_the_coffee_table():
    from recorders.expert.planner import GeodesicPlanner
    from recorders.sim import make_env

    env = make_env("room_a")
    planner = GeodesicPlanner(env)
    info = _planner_episode(env, planner, "brown_shelf", seed=0)
    assert info["is_success"] and not info["collision"] and info["spl"] > 0.9
    assert info["path_length"] >= info["shortest_path_length"] - 0.01  # L is exact: never beaten


def test_geodesic_planner_succeeds_from_random_starts_in_room_b():
    from recorders.expert.planner import GeodesicPlanner
    from recorders.sim import make_env

    env = make_env("room_b", start="random")
    planner = GeodesicPlanner(env)
    for goal in ("white_fridge", "silver_sink", "black_piano"):
        info = _planner_episode(env, planner, goal, seed=5)
        assert info["is_success"] and not info["collision"], goal
        assert info["path_length"] >= info["shortest_path_length"] - 0.01


@pytest.mark.slow
def test_warm_start_fits_the_actor_to_the_planner_and_the_critic_to_returns(tmp_path):
    import torch
    from stable_baselines3 import PPO

    from recorders.expert.objective import wrap_training_reward
    from recorders.expert.planner import collect_demonstrations, warm_start
    from recorders.expert.sb3_io import policy_kwargs
    from recorders.expert.train import make_training_env

    cfg = small_config(tmp_path, num_envs=1)
    demos = collect_demonstrations("room_a", 1, 0.0, 0, lambda env: wrap_training_reward(cfg, env), cfg.ppo.gamma)
    assert demos["success_rate"] == 1.0 and len(demos["obs"]) == len(demos["actions"]) == len(demos["returns"])
    venv = make_training_env(cfg)
    model = PPO("MlpPolicy", venv, policy_kwargs=policy_kwargs((64, 64), -1.0, True), seed=0, device="cpu")

    def action_mse():
        with torch.no_grad():
            mean = model.policy.get_distribution(torch.as_tensor(demos["obs"])).distribution.mean
        return float(((mean - torch.as_tensor(demos["actions"])) ** 2).mean())

    before = action_mse()
    logs = warm_start(model.policy, demos, epochs=8, seed=0)
    venv.close()
    assert action_mse() < 0.25 * before and logs["action_mse"] < 0.05
