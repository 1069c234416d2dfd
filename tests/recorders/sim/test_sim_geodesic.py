"""Exact geodesics: the visibility graph against hand-computed shortest paths (to 1 cm)."""

import math

import mujoco
import numpy as np
import pytest

from recorders.sim import EnvConfig, load_room, make_env
from recorders.sim.geodesic import visibility_graph
from recorders.sim.mjcf import build_room_xml

ROBOT_RADIUS = EnvConfig().robot_radius

ROOM = """
name = "geodesic_room"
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
[[objects]]
name = "grey_block"
category = "block"
color = "grey"
rgba = [0.5, 0.5, 0.5, 1]
pos = [{bx}, {by}]
parts = [{{ type = "box", size = [{hx}, {hy}, 0.3] }}]
"""


def graph_for(tmp_path, bx, by, hx, hy):
    path = tmp_path / "geodesic_room.toml"
    path.write_text(ROOM.format(bx=bx, by=by, hx=hx, hy=hy))
    spec = load_room(path)
    model = mujoco.MjModel.from_xml_string(build_room_xml(spec, EnvConfig()))
    return visibility_graph(spec, model, ROBOT_RADIUS, EnvConfig().obstacle_height)


def test_straight_path_in_open_floor_is_the_distance_minus_the_success_radius(tmp_path):
    graph = graph_for(tmp_path, bx=3.5, by=3.5, hx=0.2, hy=0.2)  # block out of the way, in a corner
    start, goal = np.array([-2.0, -1.0]), np.array([2.5, 0.5])
    expected = float(np.linalg.norm(goal - start)) - 1.5
    assert graph.distance(start, goal, 1.5) == pytest.approx(expected, abs=0.01)
    assert graph.distance(goal + (0.3, 0.0), goal, 1.5) == 0.0  # already inside the region


def test_path_around_one_corner_is_tangent_arc_tangent(tmp_path):
    # A block fills x in [-3, 0], y in [0, 3]: from (-2, -1) to (1, 2) the path bends around the corner
    # c = (0, 0), on its circle of the robot radius r: L = t_s + r * alpha + t_g - rho.
    graph = graph_for(tmp_path, bx=-1.5, by=1.5, hx=1.5, hy=1.5)
    s, g, c, r, rho = np.array([-2.0, -1.0]), np.array([1.0, 2.0]), np.zeros(2), ROBOT_RADIUS, 0.3
    ds, dg = np.linalg.norm(s - c), np.linalg.norm(g - c)
    sweep = (math.atan2(g[1], g[0]) - math.atan2(s[1], s[0])) % (2 * math.pi)  # counter-clockwise, via +x
    alpha = sweep - math.acos(r / ds) - math.acos(r / dg)
    expected = math.sqrt(ds**2 - r**2) + r * alpha + math.sqrt(dg**2 - r**2) - rho
    assert graph.distance(s, g, rho) == pytest.approx(expected, abs=0.01), (graph.distance(s, g, rho), expected)
    straight = float(np.linalg.norm(g - s)) - rho
    assert graph.distance(s, g, rho) > straight + 0.05  # the corner really is in the way
    path, length = graph.path(s, g, rho)
    assert np.linalg.norm(path[-1] - g) == pytest.approx(rho, abs=1e-3)
    assert float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1))) == pytest.approx(length, abs=1e-6)


def test_a_region_behind_a_closed_wall_is_unreachable(tmp_path):
    graph = graph_for(tmp_path, bx=0.0, by=0.5, hx=4.3, hy=0.1)  # a block wall across the whole room
    assert math.isinf(graph.distance(np.array([-2.0, -1.0]), np.array([0.0, 3.0]), 0.3))


def test_env_reports_the_exact_geodesic_from_its_start():
    env = make_env("room_a")
    for goal in env.spec_room.goal_names[:4]:
        _, info = env.reset(seed=0, options={"goal": goal})
        expected = env.geodesic.distance(np.asarray(env.spec_room.start), env.goal_position, 1.5)
        assert info["shortest_path_length"] == expected
        assert np.linalg.norm(env.goal_position - env.spec_room.start) - 1.5 <= expected  # never below the line
