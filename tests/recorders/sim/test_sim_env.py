"""The object-navigation world: observation layout, rewards, terminations, appearance, determinism."""

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from recorders.sim import ENV_IDS, LIGHT_LEVELS, V0_ENV_IDS, V0_WORLD, EnvConfig, make_env, safe_goal
from recorders.sim.env import BASE_DIM
from recorders.sim.reward import REWARD_TERMS


@pytest.fixture(scope="module")
def env():
    e = make_env("room_a")
    yield e
    e.close()


def place_robot(env, x, y, yaw, vx=0.0, vy=0.0):
    """Hand-place the robot (and optionally its world velocity), then recompute the observation."""
    d = env.data
    d.qpos[0:2] = (x, y)
    d.qpos[3:7] = (math.cos(yaw / 2), 0, 0, math.sin(yaw / 2))
    d.qvel[:] = 0
    d.qvel[0:2] = (vx, vy)
    mujoco.mj_forward(env.model, d)
    return env._observation()


def test_observation_has_159_dims_float32(env):
    obs, _ = env.reset(seed=0)
    assert obs.shape == (159,) and obs.dtype == np.float32
    assert env.observation_space.shape == (159,)


def test_goal_is_expressed_in_the_body_frame(env):
    env.reset(seed=0, options={"goal": "pink_stool"})
    gx_w, gy_w = env.goal_position
    # Robot 2 m behind the goal along world -x, facing +y: the goal is to its right (-y in body frame).
    obs = place_robot(env, gx_w - 2.0, gy_w, math.pi / 2)
    np.testing.assert_allclose(obs[0:2], [0.0, -2.0], atol=1e-5)
    bearing = math.atan2(obs[2], obs[3])
    assert bearing == pytest.approx(-math.pi / 2, abs=1e-5)


def test_velocity_is_rotated_into_the_body_frame(env):
    env.reset(seed=0)
    obs = place_robot(env, 1.0, -0.6, math.pi / 2, vx=0.0, vy=0.4)  # moving along world +y, facing +y
    np.testing.assert_allclose(obs[4:6], [0.4, 0.0], atol=1e-6)


def test_proprioception_is_the_robots_own_velocities_in_info_and_by_method(env):
    from lcla_data.schema import ROBOT_STATE, ROBOT_STATE_NAMES

    obs, info = env.reset(seed=0)
    assert info[ROBOT_STATE].shape == (len(ROBOT_STATE_NAMES),) and info[ROBOT_STATE].dtype == np.float32
    for _ in range(12):
        obs, _, _, _, info = env.step(np.array([0.45, 0.1], np.float32))
    np.testing.assert_array_equal(info[ROBOT_STATE], env.proprioception())
    np.testing.assert_array_equal(info[ROBOT_STATE], obs[[4, 6, 7, 8]])  # v_x, omega, qdot_L, qdot_R
    linear, yaw_rate, left, right = info[ROBOT_STATE]
    assert left > right > 0 and linear > 0  # left wheel driven faster, both forward
    assert yaw_rate < 0  # so the robot turns right (clockwise yaw rate)
    assert env.observation_space.shape == obs.shape == (159,)  # the privileged observation is unchanged


def test_obstacle_features_are_body_frame_and_normalised_by_dmax():
    env = make_env("room_a", clip_obstacle_features=False, obstacle_order="xy", path_hint="none")  # slot k = cluster k
    env.reset(seed=0)
    x, y, yaw = 1.0, -0.6, 0.7
    obs = place_robot(env, x, y, yaw)
    feats = obs[BASE_DIM:].reshape(50, 3)
    rel = env.map.clusters - (x, y)
    c, s = math.cos(yaw), math.sin(yaw)
    body = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], 1)
    np.testing.assert_allclose(feats[:, :2], body / 5.0, atol=1e-5)  # the default clip: test_sim_physics
    np.testing.assert_allclose(feats[:, 2], np.linalg.norm(rel, axis=1) / 5.0, atol=1e-5)
    env.close()


def test_every_reward_term_is_reported(env):
    env.reset(seed=1)
    _, reward, *_, info = env.step([0.3, 0.3])
    assert reward == pytest.approx(sum(info[f"reward_{t}"] for t in REWARD_TERMS))


def terms_at(env, x, y, yaw, prev_distance=None, vx=0.0, vy=0.0):
    place_robot(env, x, y, yaw, vx, vy)
    distance, bearing = env._distance, env._bearing
    env._prev_distance = distance if prev_distance is None else prev_distance
    success = distance < env.config.success_distance and abs(bearing) < env.config.success_heading
    return env._reward_terms(distance, bearing, success)


def test_progress_rewards_distance_gained(env):
    env.reset(seed=0, options={"goal": "white_door"})
    gx, gy = env.goal_position
    dt = env.config.control_dt
    terms = terms_at(env, gx - 3.0, gy, 0.0, prev_distance=3.1)
    assert terms["progress"] == pytest.approx(dt * 15.0 * 0.1, rel=1e-4)


def test_potential_and_facing_follow_the_paper(env):
    env.reset(seed=0, options={"goal": "white_door"})
    gx, gy = env.goal_position
    dt = env.config.control_dt
    facing_goal = terms_at(env, gx - 3.0, gy, 0.0)
    assert facing_goal["potential"] == pytest.approx(dt * -2.0 * (1 - math.exp(-3.0 / 5)) * 5, rel=1e-4)
    assert facing_goal["facing"] == pytest.approx(dt * 5.0 * (math.e - 1), rel=1e-4)
    facing_away = terms_at(env, gx - 3.0, gy, math.pi)
    assert facing_away["facing"] == pytest.approx(dt * 5.0 * (math.exp(-1) - 1), rel=1e-4)


def test_forward_reward_only_when_aligned(env):
    env.reset(seed=0, options={"goal": "white_door"})
    gx, gy = env.goal_position
    aligned = terms_at(env, gx - 3.0, gy, 0.0, vx=0.5)
    assert aligned["forward"] == pytest.approx(env.config.control_dt * 0.5 * 0.5, rel=1e-3)
    away = terms_at(env, gx - 3.0, gy, math.pi, vx=-0.5)
    assert away["forward"] == 0.0


def test_obstacle_penalty_uses_the_nearest_counted_cluster(env):
    env.reset(seed=0, options={"goal": "white_bed"})
    clusters = env.map.clusters
    goal = env.goal_position
    far_from_goal = np.linalg.norm(clusters - goal, axis=1) > 2.5
    k = int(np.nonzero(far_from_goal)[0][0])
    cx, cy = clusters[k]
    # Find a free spot 0.4 m from cluster k with no other cluster nearer.
    for angle in np.linspace(0, 2 * np.pi, 36, endpoint=False):
        px, py = cx + 0.4 * math.cos(angle), cy + 0.4 * math.sin(angle)
        dists = np.linalg.norm(clusters - (px, py), axis=1)
        if dists.argmin() == k:
            break
    terms = terms_at(env, px, py, 0.0)
    d_min = np.linalg.norm(clusters[k] - (px, py))
    expected = env.config.control_dt * -3.0 * np.clip((0.5 - d_min) / 0.5, 0, 1)
    assert terms["obstacle"] == pytest.approx(expected, rel=1e-4)
    assert terms["obstacle"] < 0


def test_obstacle_penalty_ignores_clusters_within_30cm_of_the_robot(env):
    env.reset(seed=0, options={"goal": "white_bed"})
    clusters = env.map.clusters
    goal = env.goal_position
    for k in np.argsort(-np.linalg.norm(clusters - goal, axis=1)):
        px, py = clusters[k] + (0.1, 0.0)
        if np.sort(np.linalg.norm(clusters - (px, py), axis=1))[1] > 0.5:
            break
    assert terms_at(env, px, py, 0.0)["obstacle"] == 0.0


def test_boundary_penalty_outside_the_bounds(env):
    env.reset(seed=0)
    x0, y0, x1, y1 = env.spec_room.bounds
    assert terms_at(env, x1 + 0.05, 0.0, 0.0)["boundary"] == pytest.approx(env.config.control_dt * -10.0)
    assert terms_at(env, 1.0, -0.6, 0.0)["boundary"] == 0.0


def test_success_terminates_with_bonus(env):
    env.reset(seed=0, options={"goal": "pink_stool"})
    gx, gy = env.goal_position
    # 1 m away, facing the goal: one tiny step keeps it inside the success region.
    place_robot(env, gx, gy - 1.0, math.pi / 2)
    _, _, terminated, truncated, info = env.step([0.0, 0.0])
    assert terminated and not truncated
    assert info["is_success"] and not info["collision"]
    assert info["reward_success"] == pytest.approx(env.config.control_dt * 200.0)


def test_close_but_facing_away_is_not_success(env):
    env.reset(seed=0, options={"goal": "pink_stool"})
    gx, gy = env.goal_position
    place_robot(env, gx, gy - 1.0, -math.pi / 2)
    _, _, terminated, _, info = env.step([0.0, 0.0])
    assert not terminated and info["reward_success"] == 0.0


def test_driving_into_a_wall_is_a_hard_collision():
    env = make_env("room_a", domain_randomization=False)
    env.reset(seed=0, options={"goal": "white_door"})
    x0, y0, x1, y1 = env.spec_room.bounds
    place_robot(env, 1.0, y0 + 0.3, -math.pi / 2)  # 0.4 m from the south wall, facing it
    for _ in range(100):
        _, _, terminated, truncated, info = env.step([1.0, 1.0])
        if terminated or truncated:
            break
    assert terminated and info["collision"] and not info["is_success"]
    env.close()


def test_timeout_is_a_truncation():
    env = make_env("room_a", episode_seconds=1.0)
    env.reset(seed=0, options={"goal": "white_door"})
    steps = 0
    while True:
        _, _, terminated, truncated, info = env.step([0.0, 0.0])
        steps += 1
        if terminated or truncated:
            break
    assert truncated and not terminated and steps == env.config.max_episode_steps == 30
    assert info["timeout"] and not info["is_success"] and info["spl"] == 0.0


def test_safe_goal_moves_toward_centre_and_stays_in_bounds():
    env = make_env("room_a")
    spec, cfg = env.spec_room, env.config
    target = np.array([6.2, -2.6])
    goal = safe_goal(target, spec, cfg)
    assert np.linalg.norm(goal - target) == pytest.approx(cfg.goal_clearance, abs=1e-9)
    assert np.linalg.norm(goal - spec.center) < np.linalg.norm(target - spec.center)
    corner = safe_goal(np.array([spec.bounds[2], spec.bounds[3]]), spec, cfg.with_overrides(goal_clearance=0.0))
    assert corner[0] <= spec.bounds[2] - cfg.goal_margin + 1e-9 and corner[1] <= spec.bounds[3] - cfg.goal_margin + 1e-9


def test_variant_closest_to_start_is_chosen(env):
    _, info = env.reset(seed=0, options={"goal": "green_sofa"})
    targets = np.array(env.spec_room.object("green_sofa").targets)
    assert info["goal_variant"] == int(np.argmin(np.linalg.norm(targets - env.spec_room.start, axis=1)))


def test_start_yaw_faces_goal_within_noise(env):
    for seed in range(10):
        obs, _ = env.reset(seed=seed)
        assert abs(math.atan2(obs[2], obs[3])) <= env.config.start_yaw_noise + 1e-6


def test_same_seed_and_actions_give_identical_trajectories():
    def rollout():
        e = make_env("room_a")
        obs, _ = e.reset(seed=123)
        rng = np.random.default_rng(7)
        states = [obs]
        for _ in range(60):
            obs, *_ = e.step(rng.uniform(-1, 1, 2))
            states.append(obs)
        return np.stack(states), e.model.geom_rgba.copy()

    (a, rgba_a), (b, rgba_b) = rollout(), rollout()
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(rgba_a, rgba_b)


def test_domain_randomisation_excludes_the_goal_object():
    env = make_env("room_a", domain_randomization=True)
    base = env.scene.geom_rgba0
    env.reset(seed=3, options={"goal": "red_chair"})
    goal_geoms = env.scene.object_geoms["red_chair"]
    np.testing.assert_array_equal(env.model.geom_rgba[goal_geoms], base[goal_geoms])
    others = env.scene.object_geoms["blue_chair"]
    assert not np.allclose(env.model.geom_rgba[others], base[others])
    lo, hi = env.config.color_range
    assert np.all((env.model.geom_rgba[others, :3] >= lo) & (env.model.geom_rgba[others, :3] <= hi))
    # Next episode with another goal: the red chair may be randomised, the new goal is restored.
    env.reset(seed=4, options={"goal": "blue_chair"})
    np.testing.assert_array_equal(env.model.geom_rgba[others], base[others])


def test_light_levels_change_mean_brightness_monotonically():
    env = make_env("room_b", domain_randomization=False, image_size=(64, 64))
    means = []
    for level in ("very_low", "low", "default", "high", "very_high"):
        env.reset(seed=0, options={"goal": "white_fridge", "light_level": level})
        means.append(float(env.render().mean()))
    assert all(b > a for a, b in zip(means, means[1:], strict=False)), means
    assert list(LIGHT_LEVELS) == ["very_low", "low", "default", "high", "very_high"]
    env.close()


def floor_fraction(image: np.ndarray, floor_rgb: np.ndarray) -> float:
    return float((np.abs(image.astype(float) - floor_rgb).sum(-1) < 60).mean())


def test_camera_height_moves_the_horizon():
    """A higher camera sees more floor in front of it and puts the far wall's base lower in the image."""
    env = make_env("room_a", domain_randomization=False, image_size=(96, 96), camera_pitch_deg=0.0)
    rows = []
    for offset in (-0.2, 0.0, 0.2):
        env.reset(seed=0, options={"goal": "white_door", "camera_height_offset": offset})
        place_robot(env, 1.0, -0.6, 0.0)
        img = env.render().astype(float)
        # The wall/floor boundary: the first row from the top whose centre pixels look like the floor.
        floor = np.array(env.spec_room.appearance.floor_rgb1) * 255
        center = img[:, 40:56]
        is_floor = (np.abs(center - floor).sum(-1) < 90).mean(1) > 0.5
        rows.append(int(np.argmax(is_floor)))
    assert rows[0] < rows[1] < rows[2], rows
    env.close()


def test_fast_preset_disables_shadows_and_msaa():
    env = make_env("room_a", render_preset="fast")
    assert env.model.vis.quality.shadowsize == 0 and env.model.vis.quality.offsamples == 0
    full = make_env("room_a", render_preset="full")
    assert full.model.vis.quality.shadowsize > 0


def test_episode_end_reports_spl_quantities():
    env = make_env("room_a")
    obs, info = env.reset(seed=0, options={"goal": "pink_stool"})
    assert 0 < info["shortest_path_length"] < 5
    while True:
        bearing = math.atan2(obs[2], obs[3])
        obs, _, term, trunc, info = env.step(np.clip([0.5 - 0.8 * bearing, 0.5 + 0.8 * bearing], -1, 1))
        if term or trunc:
            break
    assert info["is_success"]
    assert info["path_length"] > 0
    assert info["spl"] == pytest.approx(
        info["shortest_path_length"] / max(info["path_length"], info["shortest_path_length"])
    )


def test_unknown_goal_names_the_spec_file(env):
    with pytest.raises(KeyError, match=r"room_a\.toml.*unknown goal 'unicorn'"):
        env.reset(seed=0, options={"goal": "unicorn"})


def test_unknown_light_level_is_rejected(env):
    with pytest.raises(ValueError, match="light_level.*'dim'"):
        env.reset(seed=0, options={"light_level": "dim"})
    with pytest.raises(ValueError, match="light_level"):
        make_env("room_a", light_level="dim")


def test_config_defaults_are_the_papers():
    cfg = EnvConfig()
    assert cfg.control_dt == pytest.approx(2 / 60) and cfg.max_episode_steps == 450
    assert (cfg.action_scale, cfg.wheel_velocity_limit) == (40.0, 20.0)
    # The default world is the newest expert's (issue 8); expert v1's is V0_WORLD, the gym ids' -v0.
    assert (cfg.physics, cfg.clip_obstacle_features, cfg.obstacle_order, cfg.path_hint, cfg.start) == (
        "v1",
        True,
        "nearest",
        "pursuit",
        "fixed",
    )
    assert cfg.resolved_wheel_damping == pytest.approx(0.15 / 20.0)  # stall torque / no-load speed (issue 8)
    assert EnvConfig(**V0_WORLD).resolved_wheel_damping == 10.0  # expert v1's stiff servo
    with pytest.warns(DeprecationWarning, match="out of date"):  # gymnasium: a newer version is registered
        assert gym.make(V0_ENV_IDS["room_a"]).unwrapped.config == EnvConfig(**V0_WORLD)
    assert gym.make(ENV_IDS["room_a"]).unwrapped.config == EnvConfig()
    assert (cfg.num_obstacle_clusters, cfg.obstacle_max_distance, cfg.occupancy_cell) == (50, 5.0, 0.05)
    assert (cfg.success_distance, cfg.success_heading) == (1.5, math.pi / 6)


def test_optional_material_randomisation_spares_the_goal():
    env = make_env("room_a", randomize_materials=True)
    env.reset(seed=5, options={"goal": "red_chair"})
    m = env.model
    goal_mat, other_mat = env.scene.object_materials["red_chair"], env.scene.object_materials["blue_chair"]
    lo, hi = env.config.roughness_range
    assert lo <= m.mat_roughness[other_mat] <= hi
    assert 0.0 <= m.mat_metallic[other_mat] <= env.config.metallic_range[1]
    np.testing.assert_allclose(m.mat_shininess[goal_mat], env.scene.mat_props0[1][goal_mat])


def test_optional_light_randomisation_scales_the_lights():
    fixed = make_env("room_a", randomize_lights=False)
    fixed.reset(seed=0)
    varied = make_env("room_a", randomize_lights=True)
    scales = set()
    for seed in range(3):
        varied.reset(seed=seed)
        scale = varied.model.light_diffuse[0, 0] / fixed.model.light_diffuse[0, 0]
        lo, hi = varied.config.light_scale_range
        assert lo <= scale <= hi
        scales.add(round(float(scale), 6))
    assert len(scales) == 3


def test_mujoco_warnings_go_to_logging_not_to_a_log_file_in_the_working_directory(tmp_path, monkeypatch, caplog):
    import mujoco

    from recorders.sim import make_env

    monkeypatch.chdir(tmp_path)
    env = make_env("room_a", image_size=(16, 16))
    env.data.qpos[0] = np.inf  # MuJoCo warns "Nan, Inf or huge value in QPOS" on the next step
    with caplog.at_level("WARNING", logger="recorders.sim"):
        mujoco.mj_step(env.model, env.data)
    assert any("Nan, Inf or huge value" in r.getMessage() for r in caplog.records)
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_nearest_obstacle_order_permutes_the_xy_slots_nearest_first():
    """``obstacle_order="nearest"``: every step the 50 triples are the xy ones re-sorted by d (stable); the base
    dims, the reward and the trajectory are those of the xy order (experts v1-v3's); "nearest" is the default."""
    envs = {
        order: make_env("room_a", clip_obstacle_features=True, obstacle_order=order, path_hint="none")
        for order in ("xy", "nearest")
    }
    default = make_env("room_a", path_hint="none")
    assert default.config.obstacle_order == "nearest" and default.config.clip_obstacle_features
    obs = {k: e.reset(seed=4, options={"start": "random"})[0] for k, e in {**envs, "default": default}.items()}
    for _ in range(6):
        xy, near = obs["xy"][BASE_DIM:].reshape(50, 3), obs["nearest"][BASE_DIM:].reshape(50, 3)
        np.testing.assert_array_equal(obs["nearest"], obs["default"])  # the observation of experts v4 on
        np.testing.assert_array_equal(obs["xy"][:BASE_DIM], obs["nearest"][:BASE_DIM])
        order = np.argsort(envs["xy"]._cluster_distance, kind="stable")
        np.testing.assert_array_equal(near, xy[order])  # a permutation of the xy triples
        assert np.all(np.diff(near[:, 2]) >= 0)  # nearest first
        assert near[0, 2] == xy[:, 2].min()
        out = {k: e.step([0.4, 0.2]) for k, e in {**envs, "default": default}.items()}
        assert out["xy"][1] == out["nearest"][1]  # the reward reads the unsorted distances
        assert out["xy"][4]["reward_obstacle"] == out["nearest"][4]["reward_obstacle"]
        obs = {k: o[0] for k, o in out.items()}
    for e in (*envs.values(), default):
        e.close()


def test_unknown_obstacle_order_is_rejected():
    with pytest.raises(ValueError, match="obstacle_order"):
        make_env("room_a", obstacle_order="random")
