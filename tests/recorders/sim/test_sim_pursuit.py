"""The pursuit point (recorders/sim/pursuit.py): the planner's target and the expert's optional path hint."""

import math

import numpy as np
import pytest

from recorders.expert.planner import GeodesicPlanner
from recorders.sim import EnvConfig, make_env
from recorders.sim.controllers import steer
from recorders.sim.pursuit import clearance_levels, point_along

HINTED = dict(physics="v1", clip_obstacle_features=True, obstacle_order="nearest", domain_randomization=False)

# A partition wall at x = 0 with a 0.60 m gap (y 0 .. 0.6) and a 1.75 m opening at its north end (y 2.35 .. 4.1):
# the default clearance (0.12 + 0.22 m each side) closes the gap, 0.15 m (0.27 m) keeps it.
ROOM = """
name = "gap_room"
bounds = [-4.0, -3.0, 4.0, 4.0]
start = [-2.0, -1.0]
[appearance]
[[lights]]
pos = [0.0, 0.0, 3.0]
[[walls]]
from = [-4.15, -3.15]
to = [4.15, -3.15]
[[walls]]
from = [4.15, -3.15]
to = [4.15, 4.15]
[[walls]]
from = [4.15, 4.15]
to = [-4.15, 4.15]
[[walls]]
from = [-4.15, 4.15]
to = [-4.15, -3.15]
[[walls]]
from = [0.0, -3.15]
to = [0.0, -0.05]
[[walls]]
from = [0.0, 0.65]
to = [0.0, 2.3]
[[objects]]
name = "grey_block"
category = "block"
color = "grey"
rgba = [0.5, 0.5, 0.5, 1]
pos = [3.2, -1.0]
parts = [{ type = "box", size = [0.2, 0.2, 0.3] }]
"""


def test_clearance_levels_and_point_along():
    assert clearance_levels(0.22) == (0.22, 0.15, 0.08, 0.03)
    assert clearance_levels(0.1) == (0.1, 0.08, 0.03)
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]])
    np.testing.assert_allclose(point_along(path, 0.5), [0.5, 0.0])
    np.testing.assert_allclose(point_along(path, 1.5), [1.0, 0.5])
    np.testing.assert_allclose(point_along(path, 9.0), [1.0, 2.0])  # beyond the end: the end


def test_a_gap_the_default_clearance_closes_is_taken_with_a_smaller_one_not_the_long_way_round(tmp_path):
    room = tmp_path / "gap_room.toml"
    room.write_text(ROOM)
    env = make_env(EnvConfig(room=str(room), path_hint="pursuit", **HINTED))
    env.reset(seed=0, options={"goal": "grey_block"})
    u = env.unwrapped
    guide = u.path_guide
    start, goal, radius = np.array([-2.0, -1.0]), u.goal_position, u.config.success_distance - 0.35
    shortest = u.geodesic.distance(start, goal, radius)  # the robot-radius geodesic, through the gap
    long_way = guide.levels[0][1].distance(start, goal, radius)  # clearance 0.22: round the north end
    assert guide.levels[0][0] == 0.22 and long_way > shortest + 3.0
    target, length = guide.target(start, goal)
    assert length <= shortest * 1.1 + 0.3
    assert length == pytest.approx(guide.levels[1][1].distance(start, goal, radius))  # clearance 0.15's path
    assert np.linalg.norm(target - start) == pytest.approx(0.30, abs=1e-6)  # lookahead 2 x 0.15 m
    heading = np.arctan2(*(np.array([0.0, 0.3]) - start)[::-1])  # toward the gap's centre
    assert abs(np.arctan2(*(target - start)[::-1]) - heading) < 0.3
    # driven from the start, the planner goes through the gap and reaches the block
    planner = GeodesicPlanner(env)
    assert planner.guide is guide  # the env's guide: the label steers at the hinted point
    for _ in range(u.config.max_episode_steps):
        _, _, terminated, truncated, info = env.step(planner.action())
        if terminated or truncated:
            break
    assert info["is_success"] and not info["collision"]
    assert info["path_length"] < long_way


def test_the_hint_is_the_last_slot_and_the_planners_label_is_a_function_of_the_observation():
    plain = make_env(EnvConfig(room="room_a", start="random", path_hint="none", **HINTED))
    hinted = make_env(EnvConfig(room="room_a", start="random", path_hint="pursuit", **HINTED))
    planner = GeodesicPlanner(hinted)
    obs_p, _ = plain.reset(seed=3)
    obs_h, _ = hinted.reset(seed=3)
    u = hinted.unwrapped
    steps = 0
    while steps < 60:
        steps += 1
        # every slot but the last is the hint-free observation (nearest order: the farthest cluster is dropped)
        np.testing.assert_array_equal(obs_h[:-3], obs_p[:-3])
        direction, scaled_length = obs_h[-3:-1], obs_h[-1]
        assert np.linalg.norm(direction) == pytest.approx(1.0, abs=1e-5)
        x, y, yaw = u.robot_pose()
        target, length = u.path_guide.target(np.array([x, y]), u.goal_position)
        bearing = math.atan2(target[1] - y, target[0] - x) - yaw
        np.testing.assert_allclose(direction, [math.cos(bearing), math.sin(bearing)], atol=1e-5)
        assert scaled_length == pytest.approx(min(length / u.config.obstacle_max_distance, 1.0), abs=1e-6)
        action = planner.action()
        np.testing.assert_allclose(action, steer(math.atan2(direction[1], direction[0]), slow_turns=2.0), atol=1e-4)
        obs_p, _, term_p, trunc_p, _ = plain.step(action)
        obs_h, _, term_h, trunc_h, _ = hinted.step(action)
        assert (term_p, trunc_p) == (term_h, trunc_h)
        if term_h or trunc_h:
            break
    assert steps > 20


def test_path_hint_config_errors_name_the_field():
    with pytest.raises(ValueError, match="path_hint"):
        EnvConfig(path_hint="lidar").validate()
    with pytest.raises(ValueError, match="EnvConfig.path_clearance"):
        EnvConfig(path_hint="pursuit", path_clearance=-0.1).validate()
    with pytest.raises(ValueError, match="EnvConfig.path_lookahead"):
        EnvConfig(path_hint="pursuit", path_lookahead=0.0).validate()
