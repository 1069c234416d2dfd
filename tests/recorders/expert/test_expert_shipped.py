"""The shipped default expert (``DEFAULT_CHECKPOINT``, the newest): it exists, loads frozen, records how it was made,
acts in the env's default world and reaches goals; expert v1 (``checkpoints/room_a``) still does in its own world.

Nothing here is skipped: a missing checkpoint is a failure, since the rest of the pipeline records
with this expert by default.
"""

import json

import numpy as np
import pytest

from recorders.episodes import EpisodeRun, outcome_name
from recorders.expert import CONFIG_NAME, DEFAULT_CHECKPOINT, WEIGHTS_NAME, load_expert
from recorders.expert.checkpoint import check_observation_env
from recorders.sim import V0_WORLD, EnvConfig, make_env


@pytest.fixture(scope="module")
def expert():
    return load_expert()


def play(expert, env, goal: str, seed: int) -> dict:
    """One episode of ``expert`` in ``env`` (``EpisodeRun``, the one episode loop); its final ``info``."""
    run = EpisodeRun(env, seed, goal)
    while not run.step(expert.act(run.state)):
        pass
    return run.info


def run_episode(expert, goal: str, seed: int, room: str = "room_a", **world) -> dict:
    env = make_env(room, **world)
    info = play(expert, env, goal, seed)
    env.close()
    return info


def test_shipped_checkpoint_files_exist():
    for name in (WEIGHTS_NAME, CONFIG_NAME, "README.md"):
        assert (DEFAULT_CHECKPOINT / name).is_file(), f"missing {DEFAULT_CHECKPOINT / name}"


def test_shipped_expert_is_the_papers_actor_and_small(expert):
    assert (expert.obs_dim, expert.action_dim, expert.latent_taps) == (159, 2, (512, 256, 128))
    assert expert.num_parameters() < 500_000
    assert not any(p.requires_grad for p in expert.actor.parameters())


def test_shipped_config_records_command_commit_env_and_evaluation(expert):
    config = json.loads((DEFAULT_CHECKPOINT / CONFIG_NAME).read_text())
    assert config["training"]["command"].startswith("lcla-train-expert")
    assert config["training"]["git_commit"]
    assert config["env_config"]["room"] == "room_a"
    room_a = config["evaluation"]["room_a"]
    assert room_a["overall"]["success_rate"] >= 0.97
    assert room_a["overall"]["collision_rate"] <= 0.03
    assert "room_b" in config["evaluation"]
    # Room A at the paper's 30 episodes per goal, in the card's evaluation or its acceptance tables.
    tables = [config["evaluation"], *config.get("acceptance", {}).values()]
    assert any(
        ev.get("episodes_per_goal") == 30 for rows in tables for key, ev in rows.items() if key.startswith("room_a")
    )


def test_the_default_expert_acts_in_the_envs_default_world(expert):
    check_observation_env(expert, EnvConfig())  # raises naming the field where they differ
    with pytest.raises(ValueError, match="evaluate or record this expert with --env.physics v0"):
        check_observation_env(load_expert("room_a"), EnvConfig())  # expert v1: only in its own world


@pytest.mark.parametrize("goal", ["black_tv", "brown_shelf", "white_desk"])
@pytest.mark.parametrize("which", ["default", "v1"])
def test_shipped_expert_reaches_the_goal_in_a_fixed_seed_episode(expert, which, goal):
    # brown_shelf and white_desk are goals the obstacle-blind scripted controller crashes on.
    # Expert v1 (checkpoints/room_a, by name) in its world: --env.physics v0 --env.clip_obstacle_features false ...
    info = (
        run_episode(expert, goal, seed=0)
        if which == "default"
        else run_episode(load_expert("v1"), goal, seed=0, **V0_WORLD)
    )
    assert info["is_success"] and not info["collision"], info
    assert info["spl"] > 0.8
    # The exact geodesic is a true lower bound: no driven path is shorter than L by more than 1 cm.
    assert info["path_length"] >= info["shortest_path_length"] - 0.01


def test_shipped_expert_is_deterministic_across_loads(expert):
    obs = make_env("room_a").reset(seed=0)[0]
    again = load_expert()
    np.testing.assert_array_equal(expert.encode_all(obs)[256], again.encode_all(obs)[256])


@pytest.mark.parametrize("room", ["room_a", "room_b"])
def test_no_successful_episode_is_shorter_than_the_exact_geodesic(expert, room):
    # Issue 8: with the 16-connected grid's L, half the successful episodes drove less than "shortest".
    env = make_env(room)
    gaps = []
    goals = env.spec_room.goal_names[::3]  # a third of the goals keeps this fast (the full measure: docs/world.md)
    for goal in goals:
        info = play(expert, env, goal, seed=7)
        if outcome_name(info) == "success":
            gaps.append(info["path_length"] - info["shortest_path_length"])
    assert len(gaps) >= len(goals) // 2
    assert min(gaps) >= -0.01, min(gaps)
