"""Physics that keeps its promises (issue 8, ``physics="v1"``): on a scripted full-speed drive the measured wheel
speed stays at the 20 rad/s limit, both wheels stay on the floor and planar speed stays at what 20 rad/s allows;
with ``clip_obstacle_features`` the obstacle features are clipped to [-1, 1]. ``physics="v0"`` (expert v1's) is
measured too, so the difference is on record."""

import math

import mujoco
import numpy as np
import pytest

from recorders.sim import make_env
from recorders.sim.mjcf import WHEEL_RADIUS

LIMIT = 20.0


@pytest.fixture(scope="module")
def env():
    e = make_env("room_a", domain_randomization=False)  # the default world: physics v1, clipped, nearest-first
    assert (e.config.physics, e.config.clip_obstacle_features, e.config.obstacle_order) == ("v1", True, "nearest")
    yield e
    e.close()


def open_spot(env, clearance: float = 1.4) -> tuple[float, float]:
    """A point of Room A at least ``clearance`` from every obstacle (the geodesic graph's clearance)."""
    x0, y0, x1, y1 = env.spec_room.bounds
    grid = np.stack(np.meshgrid(np.linspace(x0, x1, 41), np.linspace(y0, y1, 41)), -1).reshape(-1, 2)
    free = grid[env.geodesic.clearance(grid) >= clearance]
    assert len(free), "Room A has no open spot for the drive"
    return tuple(free[np.argmax(env.geodesic.clearance(free))])


def drive(env, actions: list[tuple[float, float]]):
    """Apply the actions from a clear spot; per MuJoCo substep: |wheel speeds|, both wheels touching the floor."""
    env.reset(seed=0, options={"goal": "black_tv"})
    m, d = env.model, env.data
    d.qpos[0:2] = open_spot(env)
    mujoco.mj_forward(m, d)
    floor = m.geom("floor").id
    wheels = [m.geom(f"{side}_wheel_tire").id for side in ("left", "right")]
    speeds, contact, planar = [], [], []
    for a in actions:
        d.ctrl[:] = np.clip(np.asarray(a) * env.config.action_scale, -LIMIT, LIMIT)
        for _ in range(env._nstep):
            mujoco.mj_step(m, d)
            pairs = {frozenset((int(d.contact.geom1[i]), int(d.contact.geom2[i]))) for i in range(d.ncon)}
            contact.append(all(frozenset((w, floor)) in pairs for w in wheels))
            speeds.append(np.abs(d.qvel[env.scene.wheel_dofs]).max())
            planar.append(math.hypot(d.qvel[0], d.qvel[1]))
    return np.array(speeds), np.array(contact), np.array(planar)


# full speed ahead, full reverse (a 40 rad/s target step), ahead again, both arcs, stop: 7.3 s
FULL_SPEED = (
    [(1, 1)] * 45
    + [(-1, -1)] * 30
    + [(1, 1)] * 30
    + [(1, 0.3)] * 30
    + [(0.3, 1)] * 30
    + [(0, 0)] * 20
    + [(1, 1)] * 15
    + [(1, 0.3)] * 20
)


def test_full_speed_drive_respects_the_wheel_speed_limit(env):
    speeds, _, planar = drive(env, FULL_SPEED)
    assert speeds.max() <= 20.5, f"max wheel speed {speeds.max():.2f} rad/s"
    assert speeds.max() >= 19.5  # it does reach the limit
    assert planar.max() <= LIMIT * WHEEL_RADIUS * 1.03, f"planar speed {planar.max():.3f} m/s"


def test_both_wheels_stay_on_the_floor(env):
    _, contact, _ = drive(env, FULL_SPEED + [(1, -1)] * 30 + [(-1, 1)] * 30)  # and spins on the spot
    settle = 2 * env._nstep  # the robot is reset 0.5 mm above the floor
    assert contact[settle:].all(), f"a wheel left the floor in {int((~contact[settle:]).sum())} substeps"


def test_obstacle_features_are_clipped_to_unit_range(env):
    env.reset(seed=0, options={"goal": "black_tv"})
    x0, y0, x1, y1 = env.spec_room.bounds
    d = env.data
    corner = np.array([x0 + 0.3, y0 + 0.3])
    d.qpos[0:2] = corner
    mujoco.mj_forward(env.model, d)
    obs = env._observation()
    dist = np.linalg.norm(env._clusters - corner, axis=1)
    dist = dist[np.argsort(dist, kind="stable")]  # the nearest-first slots
    feats = obs[9:].reshape(-1, 3)
    far = dist > env.config.obstacle_max_distance
    assert far.any(), "no cluster is beyond d_max from the corner: the test would not exercise the clip"
    assert np.abs(feats).max() <= 1.0
    np.testing.assert_array_equal(feats[far, 2], 1.0)  # d / d_max saturates
    np.testing.assert_allclose(feats[~far, 2], dist[~far] / 5.0, rtol=1e-5)


def test_v0_physics_is_what_the_issue_measured():
    env = make_env("room_a", domain_randomization=False, physics="v0")  # expert v1's dynamics
    speeds, contact, _ = drive(env, FULL_SPEED)
    assert speeds.max() > 22.0  # the stiff servo overshoots the 20 rad/s limit
    assert not contact[2 * env._nstep :].all()  # and a wheel leaves the floor
    env.close()
