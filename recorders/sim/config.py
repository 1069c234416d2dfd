"""Configuration of the object-navigation world. Every number from the paper carries a comment naming
where it comes from (``App. X`` = the paper's appendix "PPO Teacher Training Configuration")."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Literal, get_args

from lcla_data.cli import check_choices

from .reward import RewardConfig

# Evaluation perturbations (paper Fig. "Illumination intensity perturbations" and "Camera height
# perturbations"). Light levels scale every light and the ambient term by this factor.
LIGHT_LEVELS: dict[str, float] = {
    "very_low": 0.25,
    "low": 0.5,
    "default": 1.0,
    "high": 1.6,
    "very_high": 2.4,
}
LightLevel = Literal["very_low", "low", "default", "high", "very_high"]  # the keys of LIGHT_LEVELS
CAMERA_HEIGHT_OFFSETS: tuple[float, ...] = (-0.2, 0.0, 0.2)  # metres, paper Fig. camera heights

RENDER_PRESETS: dict[str, dict[str, int]] = {
    "fast": {"shadowsize": 0, "offsamples": 0},  # CPU (llvmpipe): no shadow map, no MSAA
    "full": {"shadowsize": 4096, "offsamples": 4},  # GPU
}
RenderPreset = Literal["fast", "full"]  # the keys of RENDER_PRESETS
StartMode = Literal["fixed", "random"]  # EnvConfig.start and the reset option "start"
StartYaw = Literal["toward_goal", "uniform"]
PhysicsVersion = Literal["v0", "v1"]  # the keys of DYNAMICS
ObstacleOrder = Literal["xy", "nearest"]  # EnvConfig.obstacle_order: the order of the 50 obstacle-cluster slots
PathHint = Literal["none", "pursuit"]  # EnvConfig.path_hint: what the last obstacle slot carries
assert set(get_args(LightLevel)) == set(LIGHT_LEVELS) and set(get_args(RenderPreset)) == set(RENDER_PRESETS)
# Expert v1's world (checkpoints/room_a, the appendix's expert), EnvConfig's defaults before env v1, frozen: the
# other value of each of the four fields whose defaults are expert v5's world. The gym ids lcla/ObjectNav-Room*-v0
# keep it; on the command line: --env.physics v0 --env.clip_obstacle_features false --env.obstacle_order xy
# --env.path_hint none. No shipped expert needs another mix of the four (the retired v2-v4 did; docs/expert.md).
V0_WORLD: Mapping[str, object] = MappingProxyType(
    {"physics": "v0", "clip_obstacle_features": False, "obstacle_order": "xy", "path_hint": "none"}
)


# Two robot dynamics (EnvConfig.physics; mjcf.py builds the robot from them). "v1" (issue 8): the chassis is heavy
# enough (2 kg, the battery pack) that full wheel torque cannot lift the wheels (2 x 0.15 N m / 0.0325 m / 2.1 kg =
# 4.4 m/s^2 at most); the casters are frictionless (condim 1 *and* priority 1: MuJoCo otherwise takes the floor's
# condim 3 and friction 1 for the pair, and the dragging caster pitched the chassis into wheelies); the axle sits
# under the centre of mass (an offset CoM makes the wheels fight each other in turns: the outer one was dragged to
# 21.2 rad/s), with a rear caster on the floor and a front one 1.5 mm above it that catches forward pitch; each wheel
# touches the floor at one point (a sphere collision geom; the flat cylinder's two contact points chattered when
# turning on the spot); DC-motor wheels (EnvConfig.wheel_damping). "v0": what expert v1 was trained on (wheel speed
# reached 30 rad/s, a wheel left the floor in ~15% of steps), the default until an expert that beats v1 under "v1"
# ships.


@dataclass(frozen=True)
class RobotDynamics:
    chassis_mass: float  # kg
    wheel_x: float  # m, axle position along the chassis (the chassis box is centred on the body origin)
    front_caster_gap: float | None  # m between the front caster and the floor at rest (None: no front caster)
    caster_priority: int  # 1: the caster's condim 1 (frictionless) wins over the floor's condim 3
    wheel_collision: str  # "sphere" (one floor contact) or "cylinder" (the drawn tyre, two contacts)
    wheel_damping: float  # default velocity-actuator gain, N m s/rad


DYNAMICS: dict[str, RobotDynamics] = {
    "v0": RobotDynamics(1.0, 0.02, None, 0, "cylinder", 10.0),
    "v1": RobotDynamics(2.0, 0.0, 0.0015, 1, "sphere", 0.15 / 20.0),  # stall torque / no-load speed
}
assert set(get_args(PhysicsVersion)) == set(DYNAMICS)


@dataclass(frozen=True)
class EnvConfig:
    """Everything the env needs besides the room spec. Fields a user most often changes: ``room``, ``start``,
    ``image_size``, ``render_preset``, ``light_level``, ``camera_height_offset``,
    ``domain_randomization``. The observation and dynamics defaults (``physics``, ``clip_obstacle_features``,
    ``obstacle_order``, ``path_hint``) are the shipped default expert's world (v5); expert v1 (``checkpoints/room_a``)
    acts in ``V0_WORLD``: ``physics="v0", clip_obstacle_features=False, obstacle_order="xy", path_hint="none"``."""

    room: str = "room_a"  # room name (recorders/sim/rooms), path to a room spec TOML, or procedural:<seed>
    # --- simulation, App. "Environment and Simulation Settings"
    physics_dt: float = 1.0 / 60.0  # Delta t
    decimation: int = 2  # control step = 2/60 s
    substeps: int = 2  # MuJoCo steps per physics step (internal timestep physics_dt/substeps, for stability)
    episode_seconds: float = 15.0  # episodes capped at 15 s
    # --- actuation, App. "Robot actuation"
    action_scale: float = 40.0  # rad/s per unit action
    wheel_velocity_limit: float = 20.0  # rad/s
    # velocity-actuator gain, N m s/rad (Isaac's damping, zero stiffness); None: the physics preset's: "v0" 10 (expert
    # v1's; Isaac's 10 is in its own units, here a stiff servo whose torque limit clipped every step), "v1" a DC
    # motor's stall torque / no-load speed, 0.15 N m / 20 rad/s = 0.0075 (issue 8)
    wheel_damping: float | None = None
    physics: PhysicsVersion = "v1"  # robot dynamics (DYNAMICS): v1 issue 8's (wheels <= 20 rad/s); v0: expert v1's
    # --- observation, App. "Observation Space"
    num_obstacle_clusters: int = 50  # K
    obstacle_max_distance: float = 5.0  # d_max (m)
    occupancy_cell: float = 0.05  # m
    obstacle_height: float = 0.5  # parts reaching below this height count as obstacles (m)
    clip_obstacle_features: bool = True  # clip each o_x, o_y, d / d_max to [-1, 1] (issue 8; expert v1: false)
    obstacle_order: ObstacleOrder = "nearest"  # cluster slots: nearest: by d, every step (expert v5); xy: world (v1)
    # pursuit (expert v5): the last slot (the farthest cluster under nearest order) carries the geodesic planner's
    # pursuit point instead (body-frame unit direction, path length / d_max); none: the paper's 50 clusters (v1)
    path_hint: PathHint = "pursuit"
    path_clearance: float = 0.22  # m beyond the robot radius the hinted path keeps from obstacles (with path_hint)
    path_lookahead: float = 0.45  # m along the hinted path to the pursuit point (with path_hint)
    # --- goals and reset, App. "Goal Set and Reset Strategy"
    goal_clearance: float = 0.3  # safe goal moves this far toward the room centre (m)
    goal_margin: float = 0.2  # and is clamped to the bounds shrunk by this margin (m)
    start_yaw_noise: float = 0.5  # rad, uniform +-
    # --- start pose (docs/world.md "Start poses"); recording and training default to "random"
    start: StartMode = "fixed"  # fixed: the spec start (App.); random: clear, reachable (paper "Experimental Setup")
    start_yaw: StartYaw = "toward_goal"  # toward the goal +- start_yaw_noise, or U(-pi, pi)
    start_clearance: float = 0.25  # m, random start: least distance from the robot's centre to any obstacle
    start_min_goal_distance: float = 2.0  # m, random start: least geodesic distance to the success region
    # random start: most geodesic distance to the success region, as a share of what the robot can drive in an
    # episode (top wheel speed x wheel radius x episode_seconds: 0.65 m/s x 15 s = 9.75 m, so 7.8 m); null: no cap
    start_max_path_fraction: float | None = 0.8
    start_max_tries: int = 2000  # random start: candidate positions before giving up with an error
    # --- termination, App. "Termination and Truncation"
    success_distance: float = 1.5  # m
    success_heading: float = math.pi / 6  # rad
    collision_force_threshold: float = 1e-5  # N, "small threshold (1e-5 as configured)"
    reward: RewardConfig = field(default_factory=RewardConfig)  # weights and thresholds of the reward terms (reward.py)
    # Isaac Lab's reward manager multiplies every term by the control period (2/60 s); the weights
    # above are the paper's, so keeping that convention keeps their balance and the returns' scale.
    reward_scale_by_dt: bool = True
    # --- robot geometry (Jetbot-like), used for SPL inflation
    robot_radius: float = 0.12  # m, footprint radius
    # --- sensors and rendering
    image_size: tuple[int, int] = (224, 224)  # (height, width)
    camera_height: float = 0.35  # m above the floor; room for the -0.2 m perturbation
    camera_pitch_deg: float = 12.0  # tilted down
    camera_fovy_deg: float = 75.0  # vertical field of view (degrees)
    render_preset: RenderPreset = "fast"  # fast: no shadows or MSAA (CPU); full: 4096 shadows, 4x MSAA (GPU)
    # --- domain randomisation on reset, App. "Domain Randomization"
    domain_randomization: bool = True  # re-draw non-goal object colours on every reset
    color_range: tuple[float, float] = (0.1, 0.9)  # diffuse colour U[0.1, 0.9]^3
    randomize_materials: bool = False  # roughness U[0.2, 0.8], metallic U[0.0, 0.3]
    roughness_range: tuple[float, float] = (0.2, 0.8)  # with randomize_materials
    metallic_range: tuple[float, float] = (0.0, 0.3)  # with randomize_materials
    randomize_lights: bool = False  # light intensity scale U[light_scale_range], optional in the paper
    light_scale_range: tuple[float, float] = (0.6, 1.4)  # with randomize_lights
    # --- evaluation perturbations
    light_level: LightLevel = "default"  # scales every light: 0.25, 0.5, 1.0, 1.6, 2.4 (paper Fig. illumination)
    camera_height_offset: float = 0.0  # m added to camera_height (paper Fig. camera heights: -0.2, 0, 0.2)

    @property
    def control_dt(self) -> float:
        return self.physics_dt * self.decimation

    @property
    def reward_scale(self) -> float:
        """What every reward term is multiplied by: the control period, or 1 without ``reward_scale_by_dt``."""
        return self.control_dt if self.reward_scale_by_dt else 1.0

    @property
    def resolved_wheel_damping(self) -> float:
        return DYNAMICS[self.physics].wheel_damping if self.wheel_damping is None else self.wheel_damping

    @property
    def max_episode_steps(self) -> int:
        return int(round(self.episode_seconds / self.control_dt))

    def with_overrides(self, **kwargs) -> EnvConfig:
        return replace(self, **kwargs)

    def validate(self) -> None:
        check_choices(self, "EnvConfig.")  # light_level, render_preset, start, start_yaw, physics, obstacle_order, ...
        if not -self.camera_height + 0.05 <= self.camera_height_offset <= 1.0:
            raise ValueError(
                f"EnvConfig.camera_height_offset: {self.camera_height_offset} puts the camera at "
                f"{self.camera_height + self.camera_height_offset:.2f} m; expected a height in [0.05, "
                f"{self.camera_height + 1.0:.2f}] m"
            )
        for name in (
            "physics_dt",
            "episode_seconds",
            "action_scale",
            "obstacle_max_distance",
            "occupancy_cell",
            "path_lookahead",
        ):
            if getattr(self, name) <= 0:
                raise ValueError(f"EnvConfig.{name}: expected a positive number, found {getattr(self, name)}")
        if self.start_clearance < self.robot_radius:
            raise ValueError(
                f"EnvConfig.start_clearance: {self.start_clearance} m is less than the robot radius "
                f"{self.robot_radius} m; expected >= robot_radius"
            )
        if self.path_clearance < 0:
            raise ValueError(f"EnvConfig.path_clearance: expected a distance >= 0 m, found {self.path_clearance}")
        if self.start_max_path_fraction is not None and not self.start_max_path_fraction > 0:
            raise ValueError(
                "EnvConfig.start_max_path_fraction: expected a share > 0 of the reachable distance (or "
                f"None), found {self.start_max_path_fraction}"
            )
        if self.start_min_goal_distance < 0 or self.start_max_tries < 1:
            raise ValueError(
                "EnvConfig.start_min_goal_distance must be >= 0 and start_max_tries >= 1, found "
                f"{self.start_min_goal_distance} and {self.start_max_tries}"
            )
        if self.decimation < 1 or self.substeps < 1 or self.num_obstacle_clusters < 1:
            raise ValueError("EnvConfig.decimation, substeps and num_obstacle_clusters must be >= 1")
