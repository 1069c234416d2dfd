"""Start modes: the appendix's fixed start and seeded random collision-free, reachable starts."""

import math

import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from recorders.sim import EnvConfig, make_env
from recorders.sim.mjcf import WHEEL_RADIUS
from recorders.sim.start_pose import StartPoseError, max_start_distance, reachable_distance


@pytest.fixture(scope="module")
def env():
    return make_env("room_a", start="random")


def robot_obstacle_contacts(env) -> int:
    mujoco.mj_forward(env.model, env.data)
    geoms = env.data.contact.geom[: env.data.ncon]
    robot, obstacle = env.scene.robot_geoms, env.scene.obstacle_geoms
    return int(np.sum((robot[geoms[:, 0]] & obstacle[geoms[:, 1]]) | (robot[geoms[:, 1]] & obstacle[geoms[:, 0]])))


def test_fixed_start_is_the_default_and_uses_the_spec_start():
    env = make_env("room_a")
    _, info = env.reset(seed=3)
    assert info["start"] == "fixed"
    np.testing.assert_allclose(env.robot_pose()[:2], env.spec_room.start, atol=1e-9)


def test_random_starts_are_collision_free_clear_and_reachable(env):
    cfg = env.config
    for seed in range(12):
        _, info = env.reset(seed=seed)
        xy = env.robot_pose()[:2]
        assert info["start"] == "random"
        assert env.geodesic.clearance(xy)[0] >= cfg.start_clearance - 1e-9
        assert robot_obstacle_contacts(env) == 0
        x0, y0, x1, y1 = env.spec_room.bounds
        assert x0 <= xy[0] <= x1 and y0 <= xy[1] <= y1
        assert math.isfinite(info["shortest_path_length"])
        assert info["shortest_path_length"] >= cfg.start_min_goal_distance
        # The yaw faces the goal within the noise.
        to_goal = env.goal_position - xy
        error = (math.atan2(to_goal[1], to_goal[0]) - env.robot_pose()[2] + math.pi) % (2 * math.pi) - math.pi
        assert abs(error) <= cfg.start_yaw_noise + 1e-6


def test_random_start_is_seeded(env):
    first = env.reset(seed=11)[1]["start_position"], env.robot_pose()
    second = env.reset(seed=11)[1]["start_position"], env.robot_pose()
    other = env.reset(seed=12)[1]["start_position"]
    np.testing.assert_array_equal(first[0], second[0])
    np.testing.assert_array_equal(first[1], second[1])
    assert not np.allclose(first[0], other)


def test_random_starts_spread_over_the_room(env):
    starts = np.array([env.reset(seed=s, options={"goal": "white_bed"})[1]["start_position"] for s in range(20)])
    assert starts[:, 0].std() > 1.0 and starts[:, 1].std() > 0.8  # Room A is 10.75 x 7.14 m


def test_reset_option_overrides_the_config_start_mode():
    fixed_env = make_env("room_b")
    _, info = fixed_env.reset(seed=0, options={"start": "random"})
    assert info["start"] == "random" and not np.allclose(info["start_position"], fixed_env.spec_room.start)
    _, info = fixed_env.reset(seed=0, options={"start": "fixed"})
    np.testing.assert_allclose(info["start_position"], fixed_env.spec_room.start)
    with pytest.raises(ValueError, match=r"options\['start'\].*'fixed' or 'random'.*'anywhere'"):
        fixed_env.reset(seed=0, options={"start": "anywhere"})


def test_uniform_yaw_covers_all_headings():
    env = make_env("room_b", start="random", start_yaw="uniform")
    yaws = []
    for seed in range(30):
        env.reset(seed=seed)
        yaws.append(env.robot_pose()[2])
    yaws = np.array(yaws)
    assert yaws.min() < -2.0 and yaws.max() > 2.0


def test_impossible_start_constraints_fail_with_a_message():
    env = make_env(
        "room_b", start="random", start_min_goal_distance=50.0, start_max_tries=64, start_max_path_fraction=None
    )  # no cap: the room itself has no floor 50 m from a goal
    message = r"room_b\.toml: no random start for goal .*EnvConfig\.start_min_goal_distance"
    with pytest.raises(ValueError, match=message):
        env.reset(seed=0)


def test_the_reachable_distance_is_top_wheel_speed_times_the_episode():
    assert reachable_distance(EnvConfig()) == pytest.approx(20.0 * 0.0325 * 15.0)  # 0.65 m/s x 15 s = 9.75 m
    assert max_start_distance(EnvConfig()) == pytest.approx(0.8 * 9.75)
    slow = EnvConfig(wheel_velocity_limit=10.0, episode_seconds=20.0)
    assert reachable_distance(slow) == pytest.approx(10.0 * WHEEL_RADIUS * 20.0)
    assert reachable_distance(EnvConfig(action_scale=12.0)) == pytest.approx(12.0 * WHEEL_RADIUS * 15.0)
    assert max_start_distance(EnvConfig(start_max_path_fraction=None)) == math.inf


def test_room_a_random_starts_stay_within_80_percent_of_the_reachable_distance():
    capped, uncapped = (
        make_env("room_a", start="random"),
        make_env("room_a", start="random", start_max_path_fraction=None),
    )
    longest = 0.8 * reachable_distance(capped.config)
    for seed in (7, 13, 15):  # seeds whose uncapped start lies 8.0 to 9.1 m away: more than the robot can drive
        _, before = uncapped.reset(seed=seed)
        _, after = capped.reset(seed=seed)
        assert before["shortest_path_length"] > longest >= after["shortest_path_length"]
    _, before = uncapped.reset(seed=0)
    _, after = capped.reset(seed=0)  # a start within the cap is the same start
    np.testing.assert_array_equal(before["start_position"], after["start_position"])


def test_a_minimum_goal_distance_beyond_the_cap_fails_at_once_naming_both():
    env = make_env("room_b", start="random", episode_seconds=2.0)  # 1.3 m reachable, 1.04 m cap < the 2 m minimum
    with pytest.raises(
        StartPoseError,
        match=r"^EnvConfig\.start_min_goal_distance: 2\.0 m is more than the longest "
        r"random start allows, start_max_path_fraction 0\.8 x 1\.30 m",
    ):
        env.reset(seed=0)


def test_a_cap_that_is_no_positive_share_is_rejected():
    with pytest.raises(ValueError, match=r"EnvConfig\.start_max_path_fraction: expected a share > 0 .* found 0\.0"):
        make_env("room_b", start_max_path_fraction=0.0)


def test_start_clearance_below_the_robot_radius_is_rejected():
    with pytest.raises(ValueError, match=r"EnvConfig\.start_clearance: 0\.05 m is less than the robot radius"):
        make_env("room_a", start_clearance=0.05)


def test_random_start_env_passes_the_gymnasium_checker():
    check_env(make_env("room_b", start="random"), skip_render_check=True)


@pytest.mark.slow
def test_random_starts_are_feasible_in_200_procedural_rooms():
    """Every one of 200 unseen procedural rooms has a random start for its goals within the cap (80 % of the
    9.75 m the robot can drive in 15 s), at the exact geodesic: SR measures the policy, not the generator."""
    from recorders.sim.geodesic import visibility_graph
    from recorders.sim.mjcf import build_room_xml
    from recorders.sim.rooms import load_room
    from recorders.sim.spec_geometry import safe_goal
    from recorders.sim.start_pose import random_start

    config = EnvConfig(start="random")
    longest = max_start_distance(config)
    assert longest == pytest.approx(7.8)
    lengths = []
    for seed in range(200):
        spec = load_room(f"procedural:{seed}")
        model = mujoco.MjModel.from_xml_string(build_room_xml(spec, config))
        graph = visibility_graph(spec, model, config.robot_radius, config.obstacle_height)
        goal = spec.goal_names[seed % len(spec.goal_names)]  # one goal per room, every goal index in turn
        pose = random_start(
            np.random.default_rng(seed), spec, goal, graph, config, lambda target, s=spec: safe_goal(target, s, config)
        )
        assert config.start_min_goal_distance <= pose.shortest_path_length <= longest, (spec.source, goal)
        assert graph.distance(pose.position, pose.goal_position, config.success_distance) == pytest.approx(
            pose.shortest_path_length
        )
        lengths.append(pose.shortest_path_length)
    assert max(lengths) > 0.5 * longest  # the cap is reached for, not avoided by short rooms
