"""The object-navigation environment: a Jetbot-like robot drives to a language-named object."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from lcla_data.schema import ROBOT_STATE, robot_state_indices

from ..metrics import spl
from .config import LIGHT_LEVELS, EnvConfig
from .geodesic import VisibilityGraph, visibility_graph
from .occupancy import StaticMap, static_map
from .pursuit import PathGuide
from .reward import REWARD_KEYS, counted_near_goal, nearest_counted_obstacle, reward_terms
from .rooms import load_room
from .scene import Scene
from .spec_geometry import safe_goal
from .start_pose import closest_variant, random_start, start_yaw

BASE_DIM = 9
OBSTACLE_FEATURES = 3


def observation_dim(config: EnvConfig) -> int:
    return BASE_DIM + OBSTACLE_FEATURES * config.num_obstacle_clusters


class ObjectNavEnv(gym.Env):
    """## Description
    A differential-drive robot (two velocity-controlled wheels and a caster, Jetbot-like) starts at the
    room's fixed pose or a random one and must reach a goal object named by a language prompt. The privileged
    observation is the paper's 159-d state; the egocentric RGB camera is ``render()``. Numbers follow
    the paper's appendix "PPO Teacher Training Configuration" and live in ``EnvConfig``.

    ## Action Space
    ``Box(-1, 1, (2,))``: ``[a_L, a_R]``. Wheel velocity targets are ``action_scale * a`` (40 rad/s),
    clamped to the actuator velocity limit (20 rad/s), torque ``wheel_damping * (target - qdot)`` bounded by
    +-0.15 N m. ``physics="v1"`` (default, issue 8): a DC gear motor, 0.0075 N m s/rad (stall torque 0.15 N m
    at the 20 rad/s no-load speed), so measured wheel speed stays at the limit; the 2 kg chassis, axle under
    the centre of mass and frictionless casters keep both wheels on the floor. ``physics="v0"`` (expert v1's):
    servo gain 10.

    ## Observation Space
    ``Box(-inf, inf, (159,), float32)``, all in the robot body frame (x forward, y left):

    | index | name | unit |
    |---|---|---|
    | 0, 1 | goal position g_x, g_y | m |
    | 2, 3 | sin(beta), cos(beta), beta = bearing to the goal | - |
    | 4, 5 | planar velocity v_x, v_y | m/s |
    | 6 | yaw rate omega | rad/s |
    | 7, 8 | wheel velocities qdot_L, qdot_R | rad/s |
    | 9 + 3k .. 11 + 3k | obstacle cluster k: o_x / d_max, o_y / d_max, d / d_max | - |

    K = 50 clusters (k-means over the room's 0.05 m occupancy map, slot order: obstacle_order), d_max = 5 m. With
    ``clip_obstacle_features`` (on by default; expert v1 was trained with it off) each obstacle feature is clipped
    to [-1, 1] (our choice; the paper does not say): a cluster beyond d_max reads as d / d_max = 1 and its
    direction components saturate at +-1 (unclipped, values reached 2.07 in Room A). ``obstacle_order`` (our
    choice too; the paper does not say which cluster fills which slot): ``"nearest"`` (default, expert v5)
    re-sorts the 50 triples every step by d, nearest first (a stable sort: ties keep the xy order), so slot 0 is
    always the closest obstacle whatever the room; ``"xy"`` (expert v1) keeps the clusters' world order
    (sorted by (x, y) when the map is built), the same slot for the same cluster every step. The reward's d_min
    reads the unsorted distances.
    ``path_hint`` (our deviation from the paper; default ``"pursuit"``, expert v5; ``"none"``: expert v1 and the
    paper) overwrites the last slot (under ``"nearest"`` the farthest cluster) with the geodesic planner's pursuit
    point (``pursuit.py``): ``[cos, sin]`` of its bearing in the body frame and the shortest path's length / d_max,
    clipped to 1 (0 once the goal itself is the target). The planner's label is then a function of the
    observation.

    The observation stays this privileged vector (the expert and gymnasium's env checker rely on it).
    Policies that want the robot's proprioception only (LeRobot's ``observation.state``: what a real
    robot measures about itself) read ``info["observation.state"]``, returned by ``reset`` and every
    ``step``, or call ``proprioception()``: ``float32 (4,)`` =
    ``[v_x (m/s), omega (rad/s), qdot_L (rad/s), qdot_R (rad/s)]`` (indices 4, 6, 7, 8 above), named
    in ``lcla_data.schema.ROBOT_STATE_NAMES`` (``vel_x``, ``yaw_rate``, ``wheel_vel_left``,
    ``wheel_vel_right``).

    ## Rewards
    ``r = 15 (d_{t-1} - d_t) - 2 (1 - exp(-d_t/5)) 5 + 5 (exp(<h,g>) - 1) + 0.5 |v_xy| max(0, <h,g>)
    - 3 clip((0.5 - d_min)/0.5, 0, 1) - 10 [out of bounds] + 200 [success]``, each term multiplied by
    the control period (2/60 s) as Isaac Lab's reward manager does (``reward_scale_by_dt``). d_min
    ignores clusters within 1.5 m of the goal and within 0.3 m of the robot. Every term is reported in
    ``info["reward_<term>"]``. The terms, their weights (``RewardConfig``) and the two terms only training
    adds (``TrainingReward``) are defined in one module, ``reward.py``.

    ## Starting State
    The goal object is sampled uniformly (or ``options["goal"]``). Two start modes (``start`` field or
    ``options["start"]``):

    * ``"fixed"`` (default; the appendix): the spec's start position.
    * ``"random"`` (the paper's main text): a position drawn uniformly inside the bounds and kept when the
      robot's centre is at least ``start_clearance`` (0.25 m) from every obstacle footprint and its exact
      geodesic distance L to the success region is finite (reachable), at least ``start_min_goal_distance``
      (2 m) and at most ``start_max_path_fraction`` (0.8) of the distance the robot can drive in an episode
      (``start_pose.reachable_distance``: top wheel speed min(action_scale, wheel_velocity_limit) = 20 rad/s x
      the 0.0325 m wheel radius = 0.65 m/s, x ``episode_seconds`` 15 s = 9.75 m, so L <= 7.8 m): every random
      episode can be won in time (our addition; without it 5% of Room A's random starts were up to 9.3 m away,
      95% of the reachable distance). An error after ``start_max_tries`` candidates.

    Of the goal's target points the one closest to the start is used (or ``options["variant"]``), moved
    0.3 m toward the room centre and clamped to the bounds with a 0.2 m margin ("safe goal"). Yaw
    (``start_yaw``): ``"toward_goal"`` faces the safe goal plus U(-0.5, 0.5) rad (``start_yaw_noise``),
    ``"uniform"`` is U(-pi, pi). Everything is drawn from the env's seeded generator: the same seed gives
    the same start. With ``domain_randomization`` every non-goal object gets a diffuse colour from
    U[0.1, 0.9]^3.

    ## Episode End
    Terminated on success (d < 1.5 m and |beta| < pi/6) or hard collision (contact force between a
    robot geom and a wall/object above 1e-5 N). Truncated after 15 s (450 control steps) when neither
    happened. The last ``info`` carries ``is_success``, ``collision``, ``timeout``, ``path_length``,
    ``shortest_path_length`` (the exact any-angle geodesic from the start to the success disc around
    the goal, over the obstacles inflated by the 0.12 m robot radius, ``geodesic.py``) and ``spl``.

    ## Arguments
    ``room`` (name or spec path), ``config`` (an ``EnvConfig``), ``render_mode`` (``"rgb_array"``), any
    ``EnvConfig`` field as a keyword (``light_level="low"``, ``camera_height_offset=0.2``, ...). Reset
    options: ``goal``, ``variant``, ``start``, ``light_level``, ``camera_height_offset``. ``room`` may be
    ``"procedural:<seed>"``, a room from the seeded generator (``procedural.py``).

    ## Version History
    * v0: initial release.
    * v0 (unchanged dynamics): start modes, procedural rooms, exact geodesic SPL (the 16-connected grid's L
      was up to 3% long).
    * v0 plus opt-in ``physics="v1"`` (issue 8: DC-motor wheels, speed <= 20 rad/s, 2 kg chassis, frictionless
      casters, sphere wheel contacts) and ``clip_obstacle_features``; defaults unchanged (expert v1's world).
    * v0 plus opt-in ``obstacle_order="nearest"`` (nearest-first cluster slots); the default keeps the xy order.
    * v1: the defaults become the newest shipped expert's world, ``physics="v1"``, ``clip_obstacle_features=True``,
      ``obstacle_order="nearest"``, ``path_hint="pursuit"`` (``start`` stays ``"fixed"``). Expert v1's world stays
      one set of flags away: ``--env.physics v0 --env.clip_obstacle_features false --env.obstacle_order xy
      --env.path_hint none``.
    * v1 plus ``start_max_path_fraction`` = 0.8: random starts whose geodesic exceeds 80% of the reachable
      distance are redrawn (Room A: 50 of 969 seeded starts moved, the others unchanged; Room B: none);
      ``start_max_path_fraction=None`` gives the earlier starts exactly.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        room: str | None = None,
        config: EnvConfig | None = None,
        render_mode: str | None = "rgb_array",
        **overrides: Any,
    ):
        config = config or EnvConfig()
        if room is not None:
            overrides["room"] = room
        unknown = sorted(set(overrides) - set(EnvConfig.__dataclass_fields__))
        if unknown:
            raise TypeError(f"ObjectNavEnv: unknown config field(s) {unknown}")
        config = config.with_overrides(**overrides)
        config.validate()
        self.config = config
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / config.control_dt))}
        self.render_mode = render_mode
        self.spec_room = load_room(config.room)
        self.scene = Scene(self.spec_room, config)  # the compiled model, its handles and authored appearance
        self.model, self.data = self.scene.model, self.scene.data
        self.map: StaticMap = static_map(self.spec_room, config, self.model)
        # Exact geodesics (SPL's L, random-start reachability) over the robot-inflated obstacles.
        self.geodesic: VisibilityGraph = visibility_graph(
            self.spec_room, self.model, config.robot_radius, config.obstacle_height
        )
        if not self.geodesic.is_free(self.spec_room.start)[0]:
            raise ValueError(
                f"{self.spec_room.source}: start {list(self.spec_room.start)} is inside an obstacle "
                f"(inflated by the robot radius {config.robot_radius} m); expected free floor"
            )
        self._clusters = np.asarray(self.map.clusters, dtype=np.float64)
        self._cluster_features = _ClusterFeatures(self._clusters, config)
        # The planner's pursuit point, the optional path hint of the last obstacle slot (pursuit.py)
        self.path_guide: PathGuide | None = None
        if config.path_hint == "pursuit":
            self.path_guide = PathGuide(
                self.spec_room, self.model, config, config.path_clearance, config.path_lookahead, self.geodesic
            )
        self._nstep = config.decimation * config.substeps

        scene = self.scene
        self._wheel_dofs = tuple(scene.wheel_dofs.tolist())
        # geom pair (either order) -> a robot geom touching an obstacle geom
        robot_obstacle = scene.robot_geoms[:, None] & scene.obstacle_geoms[None, :]
        self._robot_obstacle_pair = robot_obstacle | robot_obstacle.T

        dim = observation_dim(config)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._renderer: mujoco.Renderer | None = None
        self._obs_buffer = np.zeros(dim, np.float32)
        self._proprioception_index = np.array(robot_state_indices())
        self.goal_name: str = self.spec_room.goal_names[0]
        self.goal_variant = 0
        self.goal_position = np.zeros(2)
        self.start_position = np.asarray(self.spec_room.start, dtype=np.float64)
        self._fixed_shortest: dict[tuple[str, int], float] = {}
        self._light_level = config.light_level
        self._camera_offset = config.camera_height_offset

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - {"goal", "variant", "light_level", "camera_height_offset", "start"})
        if unknown:
            raise ValueError(f"ObjectNavEnv.reset: unknown option(s) {unknown}")
        spec, cfg, rng = self.spec_room, self.config, self.np_random
        start_mode = options.get("start", cfg.start)
        if start_mode not in ("fixed", "random"):
            raise ValueError(
                f"ObjectNavEnv.reset: options['start']: expected 'fixed' or 'random', found {start_mode!r}"
            )
        goal = options.get("goal")
        if goal is None:
            goal = spec.goal_names[int(rng.integers(len(spec.goal_names)))]
        obj = spec.object(goal)  # KeyError naming the spec file and the known goals
        targets = np.asarray(obj.targets, dtype=np.float64)
        variant = options.get("variant")
        if variant is not None:
            variant = int(variant)
            if not 0 <= variant < len(targets):
                raise ValueError(f"{spec.source}: goal {goal!r} has {len(targets)} variant(s); got variant={variant}")
        self._shortest = None
        if start_mode == "random":
            pose = random_start(rng, spec, goal, self.geodesic, cfg, lambda t: safe_goal(t, spec, cfg), variant)
            start, variant, self._shortest = pose.position, pose.variant, pose.shortest_path_length
        else:
            start = np.asarray(spec.start, dtype=np.float64)
            variant = closest_variant(targets, start) if variant is None else variant
        self.goal_name, self.goal_variant = goal, variant
        self.goal_position = safe_goal(targets[variant], spec, cfg)
        self.start_position = start.copy()
        yaw = start_yaw(rng, start, self.goal_position, cfg)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self.scene.place_robot(start[0], start[1], yaw)
        self._apply_appearance(options)
        mujoco.mj_forward(m, d)

        self._steps = 0
        self._path_length = 0.0
        self._prev_xy = (float(d.qpos[0]), float(d.qpos[1]))
        self._prev_distance = float(np.linalg.norm(self.goal_position - self._prev_xy))
        if self._shortest is None:  # the fixed start: one geodesic per goal variant, memoised
            key = (goal, variant)
            if key not in self._fixed_shortest:
                self._fixed_shortest[key] = self.geodesic.distance(start, self.goal_position, cfg.success_distance)
            self._shortest = self._fixed_shortest[key]
        # Clusters near the goal never count toward the obstacle penalty; fixed for the episode.
        self._penalized = counted_near_goal(self._clusters, self.goal_position, cfg.reward)
        obs = self._observation()
        info = {
            "goal": goal,
            "goal_variant": variant,
            "goal_position": self.goal_position.copy(),
            "goal_label": obj.label,
            "start": start_mode,
            "start_position": start.copy(),
            "shortest_path_length": self._shortest,
            "light_level": self._light_level,
            "camera_height_offset": self._camera_offset,
            ROBOT_STATE: self.proprioception(),
        }
        return obs, info

    def step(self, action):
        cfg, d = self.config, self.data
        left, right = np.asarray(action, dtype=np.float64).reshape(2).tolist()
        scale, limit = cfg.action_scale, cfg.wheel_velocity_limit  # clip to the box, scale, clamp to the limit
        d.ctrl[0] = min(max(min(max(left, -1.0), 1.0) * scale, -limit), limit)
        d.ctrl[1] = min(max(min(max(right, -1.0), 1.0) * scale, -limit), limit)
        mujoco.mj_step(self.model, d, nstep=self._nstep)
        self._steps += 1

        obs = self._observation()
        x, y = self._xy
        px, py = self._prev_xy
        self._path_length += math.hypot(x - px, y - py)
        self._prev_xy = (x, y)
        distance, bearing = self._distance, self._bearing
        collision = self._hard_collision()
        success = distance < cfg.success_distance and abs(bearing) < cfg.success_heading
        terms = self._reward_terms(distance, bearing, success)
        reward = float(sum(terms.values()))
        self._prev_distance = distance

        terminated = bool(success or collision)
        truncated = bool(not terminated and self._steps >= cfg.max_episode_steps)
        info: dict[str, Any] = dict(zip(REWARD_KEYS, terms.values(), strict=True))
        info.update(distance_to_goal=distance, heading_error=bearing, goal=self.goal_name)
        info[ROBOT_STATE] = self.proprioception()
        if terminated or truncated:
            shortest = self._shortest
            info.update(
                is_success=bool(success),
                collision=bool(collision and not success),
                timeout=truncated,
                path_length=self._path_length,
                shortest_path_length=shortest,
                spl=spl(success, shortest, self._path_length),
                episode_steps=self._steps,
                final_geodesic_distance=0.0 if success else self._geodesic_to_goal(np.array(self._xy)),
            )
        return obs, reward, terminated, truncated, info

    def _geodesic_to_goal(self, xy: np.ndarray) -> float:
        """The exact geodesic from ``xy`` to the success disc (Habitat's end-of-episode distance to goal); the
        straight line where no free path exists (a robot pressed into an obstacle)."""
        distance = self.geodesic.distance(
            np.asarray(xy, dtype=np.float64), self.goal_position, self.config.success_distance
        )
        if not math.isfinite(distance):
            distance = max(0.0, float(np.linalg.norm(self.goal_position - xy)) - self.config.success_distance)
        return float(distance)

    def render(self):
        if self._renderer is None:
            h, w = self.config.image_size
            self._renderer = mujoco.Renderer(self.model, h, w)
        self._renderer.update_scene(self.data, camera=self.scene.camera)
        return self._renderer.render()

    def render_depth(self) -> np.ndarray:
        """The ego camera's depth, float32 (H, W) in metres (a second pass of the same renderer)."""
        self.render()  # creates the renderer and updates the scene
        self._renderer.enable_depth_rendering()
        try:
            return np.asarray(self._renderer.render(), np.float32)
        finally:
            self._renderer.disable_depth_rendering()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------ state and reward
    def robot_pose(self) -> np.ndarray:
        """(x, y, yaw) in the world frame."""
        return np.array(self._pose())

    def _pose(self) -> tuple[float, float, float]:
        x, y, _, qw, qx, qy, qz = self.data.qpos[0:7].tolist()
        return x, y, math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy**2 + qz**2))

    def proprioception(self) -> np.ndarray:
        """The robot's own measurements at the latest observation, ``float32 (4,)`` in
        ``ROBOT_STATE_NAMES`` order (see the Observation Space section)."""
        return self._obs_buffer[self._proprioception_index]  # a new array (fancy indexing copies)

    def _observation(self) -> np.ndarray:
        # Every step pays for this: plain floats for the scalars, a few numpy calls over all clusters at once
        # (_ClusterFeatures: the same operations per element as the formulas above, so the same bits).
        cfg = self.config
        x, y, yaw = self._pose()
        c, s = math.cos(yaw), math.sin(yaw)
        goal_x, goal_y = self.goal_position.tolist()
        gx_w, gy_w = goal_x - x, goal_y - y
        gx, gy = c * gx_w + s * gy_w, -s * gx_w + c * gy_w  # world -> body
        bearing = math.atan2(gy, gx)
        qvel = self.data.qvel.tolist()
        vx_w, vy_w = qvel[0], qvel[1]
        left, right = self._wheel_dofs
        obs = self._obs_buffer
        obs[0:9] = (
            gx,
            gy,
            math.sin(bearing),
            math.cos(bearing),
            c * vx_w + s * vy_w,
            -s * vx_w + c * vy_w,
            qvel[5],  # free joint angular velocity is in the body frame
            qvel[left],
            qvel[right],
        )
        feats = obs[BASE_DIM:].reshape(-1, OBSTACLE_FEATURES)
        dist = self._cluster_features.fill(feats, x, y, c, s)
        inv = 1.0 / cfg.obstacle_max_distance
        if self.path_guide is not None:  # the last slot: the pursuit point's direction and the path's length
            target, length = self.path_guide.target(np.array([x, y]), self.goal_position)
            target_x, target_y = target.tolist()
            tx_w, ty_w = target_x - x, target_y - y
            tx, ty = c * tx_w + s * ty_w, -s * tx_w + c * ty_w
            norm = math.hypot(tx, ty)
            if norm < 1e-9:  # the robot stands on the target: point at the goal
                tx, ty, norm = gx, gy, max(math.hypot(gx, gy), 1e-9)
            feats[-1] = (tx / norm, ty / norm, min(length * inv, 1.0))
        self._xy = (x, y)
        self._distance = math.hypot(gx, gy)
        self._bearing = bearing
        self._cluster_distance = dist  # in the xy order of self._clusters and self._penalized (the reward's)
        return obs.copy()

    def _reward_terms(self, distance: float, bearing: float, success: bool) -> dict[str, float]:
        """This step's terms of the reward (``reward.py``, the one definition) from the env's state."""
        cfg, d = self.config, self.data
        vx, vy = d.qvel[0:2].tolist()
        d_min = nearest_counted_obstacle(self._cluster_distance, self._penalized, cfg.reward)
        x, y = d.qpos[0:2].tolist()
        x0, y0, x1, y1 = self.spec_room.bounds
        out_of_bounds = not (x0 <= x <= x1 and y0 <= y <= y1)
        return reward_terms(
            cfg.reward,
            cfg.reward_scale,
            self._prev_distance,
            distance,
            bearing,
            math.hypot(vx, vy),
            d_min,
            out_of_bounds,
            success,
        )

    def _hard_collision(self) -> bool:
        d = self.data
        ncon = d.ncon
        if ncon == 0:
            return False
        geoms = d.contact.geom[:ncon]
        candidates = self._robot_obstacle_pair[geoms[:, 0], geoms[:, 1]]  # contacts between the robot and an obstacle
        if not np.count_nonzero(candidates):  # the C call; ndarray.any goes through a Python wrapper
            return False
        force = np.zeros(6)
        for i in candidates.nonzero()[0].tolist():
            mujoco.mj_contactForce(self.model, d, i, force)
            if np.linalg.norm(force[:3]) > self.config.collision_force_threshold:
                return True
        return False

    # ------------------------------------------------------------------ appearance
    def _apply_appearance(self, options: dict[str, Any]) -> None:
        m, cfg, rng, scene = self.model, self.config, self.np_random, self.scene
        level = options.get("light_level", cfg.light_level)
        if level not in LIGHT_LEVELS:
            raise ValueError(f"light_level: unknown level {level!r}; expected one of {list(LIGHT_LEVELS)}")
        offset = float(options.get("camera_height_offset", cfg.camera_height_offset))
        if offset != cfg.camera_height_offset:
            cfg.with_overrides(camera_height_offset=offset).validate()
        self._light_level, self._camera_offset = level, offset

        scene.restore_appearance()
        if cfg.domain_randomization:
            lo, hi = cfg.color_range
            for name, geoms in scene.object_geoms.items():
                if name == self.goal_name:
                    continue  # the goal keeps its appearance: the prompt names its colour
                m.geom_rgba[geoms, :3] = rng.uniform(lo, hi, 3)
                if cfg.randomize_materials:
                    mat = scene.object_materials[name]
                    roughness = rng.uniform(*cfg.roughness_range)
                    metallic = rng.uniform(*cfg.metallic_range)
                    m.mat_roughness[mat], m.mat_metallic[mat] = roughness, metallic
                    # The classic OpenGL renderer reads specular/shininess/reflectance.
                    m.mat_shininess[mat] = 1.0 - roughness
                    m.mat_specular[mat] = 0.2 + 0.8 * metallic
                    m.mat_reflectance[mat] = 0.5 * metallic

        scale = LIGHT_LEVELS[level]
        if cfg.randomize_lights:
            scale *= float(rng.uniform(*cfg.light_scale_range))
        scene.set_light_scale(scale)
        scene.set_camera_height_offset(offset)


class _ClusterFeatures:
    """The obstacle slots of the observation: for cluster k at (x_k, y_k) and the robot at (x, y) with heading
    (cos, sin) = (c, s), ``[(r_x c + r_y s) / d_max, (r_y c - r_x s) / d_max, |r| / d_max]`` with r = cluster - robot,
    clipped to [-1, 1] when ``clip_obstacle_features``, in ``obstacle_order``. The same float operations per element
    as those formulas written out column by column (so the same bits: a + b and a + (-b) round alike), in a few numpy
    calls on preallocated (4, K) and (3, K) buffers, which live as long as the env (the cluster map is fixed)."""

    def __init__(self, clusters: np.ndarray, config: EnvConfig):
        self.positions = np.ascontiguousarray(np.tile(clusters.T, (2, 1)))  # (4, K): x_k, y_k, x_k, y_k
        self.inv = 1.0 / config.obstacle_max_distance
        self.clip, self.nearest = config.clip_obstacle_features, config.obstacle_order == "nearest"
        k = len(clusters)
        self._robot = np.zeros((4, 1))  # x, y, x, y
        self._weights = np.zeros((4, 1))  # c, s, -s, c
        self._relative = np.zeros((4, k))  # r_x, r_y, r_x, r_y
        self._products = np.zeros((4, k))  # r_x c, r_y s, r_x (-s), r_y c
        self._squares = np.zeros((2, k))  # r_x^2, r_y^2
        self._sums = np.zeros((3, k))  # body x, body y, |r|^2 -> |r|
        self._scaled = np.zeros((3, k))  # the features in the clusters' (x, y) order

    def fill(self, feats: np.ndarray, x: float, y: float, c: float, s: float) -> np.ndarray:
        """Write the (K, 3) slots ``feats``; returns the distances |r| in the clusters' order (a buffer view, valid
        until the next call)."""
        robot, weights, relative, products, sums, scaled = (
            self._robot,
            self._weights,
            self._relative,
            self._products,
            self._sums,
            self._scaled,
        )
        robot[0, 0] = robot[2, 0] = x
        robot[1, 0] = robot[3, 0] = y
        weights[0, 0], weights[1, 0], weights[2, 0], weights[3, 0] = c, s, -s, c
        np.subtract(self.positions, robot, out=relative)
        np.multiply(relative, weights, out=products)
        np.multiply(relative[:2], relative[:2], out=self._squares)
        np.add(products[0::2], products[1::2], out=sums[:2])
        dist = np.add(self._squares[0], self._squares[1], out=sums[2])
        np.sqrt(dist, out=dist)
        np.multiply(sums, self.inv, out=scaled)
        if self.clip:  # beyond d_max every feature saturates (the paper is silent; issue 8)
            np.minimum(np.maximum(scaled, -1.0, out=scaled), 1.0, out=scaled)
        if self.nearest:  # slot k = the k-th nearest cluster (stable: ties keep the xy order)
            feats[:] = scaled.T[dist.argsort(kind="stable")]
        else:
            feats[:] = scaled.T
        return dist
