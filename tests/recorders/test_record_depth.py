"""Optional depth (issue 8; the paper logs RGB and depth): ``--depth true`` records the ego camera's depth as
``observation.images.ego_depth``, readable by LeRobot, equal to the env's depth up to the 8-bit encoding."""

import json

import numpy as np

from lcla_data import schema
from lcla_data.dataset import open_dataset
from recorders.sim import make_env


def test_depth_round_trips_through_the_encoding():
    depth = np.array([[0.0, 0.5, 3.3], [9.99, 12.0, 1.0]], np.float32)
    decoded = schema.decode_depth(schema.encode_depth(depth))
    np.testing.assert_allclose(decoded, np.clip(depth, 0, schema.DEPTH_MAX_M), atol=schema.DEPTH_MAX_M / 255)


def test_env_depth_is_metres_along_the_view():
    env = make_env("room_a", image_size=(32, 32))
    env.reset(seed=0)
    depth = env.render_depth()
    rgb = env.render()  # the RGB pass still works after a depth pass
    assert depth.shape == (32, 32) and rgb.shape == (32, 32, 3) and rgb.dtype == np.uint8
    assert 0.05 < depth.min() < np.median(depth) < 15.0  # the floor in front of the robot, walls (the sky: far)
    env.close()


def test_recording_with_depth_stores_the_depth_video(tmp_path, record_tiny):
    root = record_tiny(tmp_path / "depth", depth=True, num_frames=20)
    meta = json.loads((root / schema.ROOM_META).read_text())
    assert meta["depth"] == {"key": "observation.images.ego_depth", "max_m": schema.DEPTH_MAX_M}
    dataset = open_dataset(root)
    assert schema.depth_key() in dataset.meta.camera_keys
    frame = dataset[0]
    depth = schema.decode_depth(frame[schema.depth_key()].numpy())
    assert depth.shape == (64, 64) and 0.05 < float(depth.min()) < float(depth.max()) <= schema.DEPTH_MAX_M
    env = make_env("room_a", image_size=(64, 64))  # the same first frame: fixed seed, fixed start, no motion yet
    env.reset(seed=0, options={"goal": env.spec_room.goal_names[0]})
    expected = np.clip(env.render_depth(), 0, schema.DEPTH_MAX_M)
    assert np.median(np.abs(depth - expected)) < 0.15  # video compression on top of the 4 cm levels
