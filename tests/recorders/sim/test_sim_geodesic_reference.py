"""The fast geodesic query (``VisibilityGraph.path``: exact tests in ``recorders/sim/visibility.py``, node scans
kept from one query to the next) answers as the all-shapely query it replaced (``geodesic_reference.py``), so the
path hint's observations are unchanged."""

import numpy as np
import pytest
from geodesic_reference import reference_path

from recorders.expert import load_expert
from recorders.sim import EnvConfig, make_env
from recorders.sim.geodesic import VisibilityGraph

ROOMS = ("room_a", "room_b", "procedural:3", "procedural:7")
# Room A and Room B from fixed and random starts and two procedural rooms, driven by the default expert.
EPISODES = (
    ("room_a", "fixed", 0),
    ("room_a", "random", 1),
    ("room_b", "fixed", 2),
    ("room_b", "random", 3),
    ("procedural:3", "random", 4),
    ("procedural:7", "fixed", 5),
)


@pytest.fixture(scope="module")
def expert():
    return load_expert(None)


@pytest.mark.parametrize("room", ROOMS)
def test_every_clearance_level_answers_as_the_reference_on_walks_and_jumps(room):
    env = make_env(EnvConfig(room=room, start="random"))
    u = env.unwrapped
    x0, y0, x1, y1 = u.spec_room.bounds
    rng = np.random.default_rng(0)
    radius = u.config.success_distance - 0.35
    queries = 0
    for seed in (0, 1):
        env.reset(seed=seed)
        goal = u.goal_position.copy()
        for clearance, graph in u.path_guide.levels:
            point = np.zeros(2)
            for i in range(80):  # short walks (the anchors and remembered edges in play) from random jumps
                point = rng.uniform((x0, y0), (x1, y1)) if i % 20 == 0 else point + rng.normal(0.0, 0.03, 2)
                path, length = graph.path(point, goal, radius)
                expected, expected_length = reference_path(graph, point, goal, radius)
                assert path.shape == expected.shape, (room, clearance, point)
                np.testing.assert_allclose(path, expected, rtol=0, atol=1e-9, err_msg=f"{room} {clearance} {point}")
                assert length == pytest.approx(expected_length, rel=0, abs=1e-9)
                queries += 1
    assert queries == 2 * len(u.path_guide.levels) * 80


def _play(env, seed: int, actions=None, act=None):
    """One episode: observations (and the actions taken) and the last info."""
    obs, _ = env.reset(seed=seed)
    observations, taken = [obs], []
    for step in range(env.unwrapped.config.max_episode_steps):
        action = act(obs) if actions is None else actions[step]
        obs, _, terminated, truncated, info = env.step(action)
        observations.append(obs)
        taken.append(action)
        if terminated or truncated:
            break
    return np.asarray(observations), taken, info


@pytest.mark.parametrize(("room", "start", "seed"), EPISODES)
def test_expert_episode_observations_equal_the_reference_implementations(expert, monkeypatch, room, start, seed):
    config = EnvConfig(room=room, start=start)
    assert config.path_hint == "pursuit"
    fast, actions, info = _play(make_env(config), seed, act=expert.act)
    monkeypatch.setattr(VisibilityGraph, "path", reference_path)
    reference, _, reference_info = _play(make_env(config), seed, actions=actions)
    assert fast.shape == reference.shape and len(fast) > 20
    np.testing.assert_allclose(fast, reference, rtol=0, atol=1e-6)  # every slot, the hint's three included
    for key in ("shortest_path_length", "final_geodesic_distance", "path_length"):
        assert info[key] == pytest.approx(reference_info[key], rel=0, abs=1e-9)
