"""Expert v2 trains over a pool of rooms (issue 8): Room A plus procedural rooms, never Room B."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from recorders.expert.room_pool import RoomPoolEnv, split_rooms, training_rooms
from recorders.sim import EnvConfig


def test_training_rooms_never_include_room_b():
    assert training_rooms("room_a", 3, 10) == ["room_a", "procedural:10", "procedural:11", "procedural:12"]
    with pytest.raises(ValueError, match=r"TrainConfig\.env\.room: 'room_b' is held out"):
        training_rooms("room_b", 3, 0)


def test_split_rooms_gives_room_a_its_envs_and_every_other_room_one_env():
    rooms = ["room_a"] + [f"procedural:{i}" for i in range(10)]
    split = split_rooms(rooms, num_envs=6, base_envs=2)
    assert split[:2] == [["room_a"], ["room_a"]]
    others = [r for s in split[2:] for r in s]
    assert sorted(others) == sorted(rooms[1:]) and len(others) == len(set(others))


def test_room_pool_env_passes_the_checker_and_draws_rooms_by_seed():
    pool = RoomPoolEnv(["room_a", "procedural:5"], EnvConfig(start="random", domain_randomization=False))
    check_env(pool, skip_render_check=True)
    drawn = [pool.reset(seed=s)[1]["room"] for s in range(12)]
    assert set(drawn) == {"room_a", "procedural:5"}
    assert drawn == [pool.reset(seed=s)[1]["room"] for s in range(12)]  # seeded
    obs, info = pool.reset(seed=3)
    obs2, _, _, _, info2 = pool.step(np.zeros(2, np.float32))
    assert info2["room"] == info["room"] and obs2.shape == (159,)
    pool.close()
