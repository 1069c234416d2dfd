"""Room specs are data: counts, validation errors, static maps, registration."""

import math
import re

import gymnasium as gym
import numpy as np
import pytest

from recorders.sim import ENV_IDS, EnvConfig, RoomSpecError, load_room, make_env
from recorders.sim.mjcf import build_room_xml
from recorders.sim.occupancy import compute_static_map
from recorders.sim.room_spec import ROOMS_DIR


def test_room_a_has_18_targets_and_room_b_12():
    a, b = load_room("room_a"), load_room("room_b")
    assert len(a.objects) == 18 and len(b.objects) == 12
    assert a.bounds == (-4.25, -3.64, 6.5, 3.5)


def test_room_b_shares_exactly_two_categories_with_room_a():
    a, b = load_room("room_a"), load_room("room_b")
    shared = set(a.categories) & set(b.categories)
    assert len(shared) == 2
    for category in shared:  # with a new appearance
        colours_a = {o.color for o in a.objects if o.category == category}
        colours_b = {o.color for o in b.objects if o.category == category}
        assert not colours_a & colours_b


@pytest.mark.parametrize("room", ["room_a", "room_b"])
def test_every_goal_is_reachable_from_the_start(room):
    env = make_env(room)
    for obj in env.spec_room.objects:
        env.reset(seed=0, options={"goal": obj.name})
        assert math.isfinite(env._shortest), obj.name


def test_kmeans_cluster_centres_are_deterministic():
    spec, cfg = load_room("room_a"), EnvConfig()
    import mujoco

    model = mujoco.MjModel.from_xml_string(build_room_xml(spec, cfg))
    first, second = compute_static_map(spec, cfg, model), compute_static_map(spec, cfg, model)
    np.testing.assert_array_equal(first.clusters, second.clusters)
    assert first.clusters.shape == (50, 2)
    # Centres lie on occupied space (walls, furniture), inside the mapped region.
    x0, y0, x1, y1 = spec.bounds
    assert np.all((first.clusters[:, 0] > x0 - 0.6) & (first.clusters[:, 0] < x1 + 0.6))


def test_gymnasium_ids_and_vector_env():
    env = gym.make(ENV_IDS["room_b"])
    obs, _ = env.reset(seed=0)
    assert obs.shape == (159,) and env.unwrapped.spec_room.name == "room_b"
    vec = gym.make_vec(ENV_IDS["room_a"], num_envs=3, vectorization_mode="sync")
    obs, _ = vec.reset(seed=[0, 1, 2])
    assert obs.shape == (3, 159)
    obs, reward, terminated, truncated, _ = vec.step(np.zeros((3, 2), np.float32))
    assert reward.shape == (3,)
    vec.close()


SPEC = """
name = "room_c"
bounds = [-2.0, -2.0, 2.0, 2.0]
start = [0.0, 0.0]
[appearance]
[[lights]]
pos = [0.0, 0.0, 3.0]
[[walls]]
from = [-2.1, -2.1]
to = [2.1, -2.1]
[[objects]]
name = "red_box"
category = "box"
color = "red"
rgba = [0.9, 0.1, 0.1, 1]
pos = [1.5, 1.5]
parts = [{ type = "box", size = [0.2, 0.2, 0.2] }]
"""


def write(tmp_path, text):
    path = tmp_path / "room_c.toml"
    path.write_text(text)
    return path


def test_a_new_room_is_a_new_spec_file(tmp_path):
    env = make_env(str(write(tmp_path, SPEC)), num_obstacle_clusters=5)
    obs, info = env.reset(seed=0)
    assert info["goal"] == "red_box" and obs.shape == (9 + 15,)
    assert env.render().shape == (224, 224, 3)


def test_unknown_room_lists_the_known_ones():
    with pytest.raises(RoomSpecError, match="unknown room 'room_z'.*room_a, room_b"):
        load_room("room_z")


@pytest.mark.parametrize(
    "edit, field, message",
    [
        (lambda s: s.replace('category = "box"\n', ""), r"objects\[0\]\.category", "missing required field"),
        (
            lambda s: s.replace("size = [0.2, 0.2, 0.2]", "size = [0.2, -0.2, 0.2]"),
            r"objects\[0\]\.parts\[0\]\.size\[1\]",
            "positive",
        ),
        (
            lambda s: s.replace("pos = [1.5, 1.5]", "pos = [1.5, 1.5]\ntargets = [[3.0, 0.0]]"),
            r"objects\[0\]\.targets\[0\]",
            "outside the bounds",
        ),
        (lambda s: s.replace("bounds = [-2.0, -2.0, 2.0, 2.0]\n", ""), "bounds", "missing required field"),
        (lambda s: s.replace('type = "box"', 'type = "cone"'), r"objects\[0\]\.parts\[0\]\.type", "expected one of"),
    ],
)
def test_malformed_specs_name_the_file_and_field(tmp_path, edit, field, message):
    path = write(tmp_path, edit(SPEC))
    with pytest.raises(RoomSpecError) as err:
        load_room(path)
    text = str(err.value)
    assert str(path) in text
    assert re.search(field, text), text
    assert message in text


def test_shipped_specs_all_load():
    for path in sorted(ROOMS_DIR.glob("*.toml")):
        spec = load_room(path)
        assert spec.goal_names and spec.digest


def test_geodesic_in_open_space_is_the_straight_line(tmp_path):
    env = make_env(str(write(tmp_path, SPEC)), num_obstacle_clusters=5)
    goal = np.array([-1.0, 1.2])  # open floor: the straight line from the start is free
    expected = np.linalg.norm(goal - np.array(env.spec_room.start)) - 0.5
    assert env.geodesic.distance(np.array(env.spec_room.start), goal, 0.5) == pytest.approx(expected, abs=0.01)


def test_a_start_inside_an_obstacle_is_rejected(tmp_path):
    with pytest.raises(ValueError, match=r"room_c\.toml: start \[1\.5, 1\.5\] is inside an obstacle"):
        make_env(
            str(write(tmp_path, SPEC.replace("start = [0.0, 0.0]", "start = [1.5, 1.5]"))), num_obstacle_clusters=5
        )


def test_static_map_cache_round_trips_through_disk(tmp_path, monkeypatch):
    from recorders.sim import occupancy

    monkeypatch.setenv("LCLA_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(occupancy, "_MEMORY", {})
    first = make_env("room_b").map
    files = list((tmp_path / "cache" / "static_maps").glob("room_b-*.npz"))
    assert len(files) == 1
    monkeypatch.setattr(occupancy, "_MEMORY", {})
    second = make_env("room_b").map
    np.testing.assert_array_equal(first.clusters, second.clusters)
    np.testing.assert_array_equal(first.occupied, second.occupied)
