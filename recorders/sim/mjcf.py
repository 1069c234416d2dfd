"""Builds MJCF for a room spec plus the Jetbot-like robot.

The generated model reads like a MuJoCo Menagerie file: everything is named, shared attributes live
in ``<default>`` classes, units are SI. Collision filtering (contype/conaffinity bit masks):

* bit 1 (``FLOOR``): the floor accepts contacts from the robot's wheels and caster,
* bit 2 (``OBSTACLE``): walls, target objects and clutter accept contacts from any robot geom.

Static geoms never collide with each other (they all belong to the world body).
"""

from __future__ import annotations

import math
from xml.sax.saxutils import quoteattr

from .config import DYNAMICS, RENDER_PRESETS, EnvConfig
from .room_spec import Part, RoomObject, RoomSpec

FLOOR, OBSTACLE = 1, 2

# Jetbot-like differential drive (NVIDIA JetBot: 65 mm wheels, ~120 mm track).
WHEEL_RADIUS = 0.0325  # m
WHEEL_HALF_WIDTH = 0.011  # m
WHEEL_TRACK = 0.12  # m, distance between wheel centres
CHASSIS_HALF = (0.075, 0.05, 0.025)  # m, box half-sizes
CASTER_RADIUS = 0.015  # m
WHEEL_MASS = 0.05  # kg
WHEEL_ARMATURE = 1e-4  # kg m^2, reflected rotor inertia
WHEEL_TORQUE_LIMIT = 0.15  # N m per wheel: stall torque of a small gear motor (see EnvConfig.wheel_damping)

ROBOT_BODY = "jetbot"
EGO_CAMERA = "ego_camera"
LEFT_WHEEL_JOINT, RIGHT_WHEEL_JOINT = "left_wheel_joint", "right_wheel_joint"


def _f(values) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def object_geom_name(obj: RoomObject, index: int) -> str:
    return f"{obj.name}_part{index}"


def _part_geom(obj: RoomObject, index: int, part: Part) -> str:
    cls = "obstacle" if part.collide else "visual"
    rgba = part.rgba or obj.rgba
    return (
        f'      <geom name="{object_geom_name(obj, index)}" class="{cls}" type="{part.type}" '
        f'size="{_f(part.size)}" pos="{_f(part.pos)}" euler="{_f(part.euler_deg)}" rgba="{_f(rgba)}" '
        f'material="mat_{obj.name}"/>'
    )


def _object_body(obj: RoomObject, group: str) -> str:
    geoms = "\n".join(_part_geom(obj, i, p) for i, p in enumerate(obj.parts))
    return (
        f"    <!-- {group}: {obj.label} -->\n"
        f'    <body name="{obj.name}" pos="{obj.pos[0]:.6g} {obj.pos[1]:.6g} 0" '
        f'euler="0 0 {math.degrees(obj.yaw):.6g}">\n{geoms}\n    </body>'
    )


def _wall_geom(index: int, wall) -> str:
    (x0, y0), (x1, y1) = wall.start, wall.end
    length = math.hypot(x1 - x0, y1 - y0)
    yaw = math.degrees(math.atan2(y1 - y0, x1 - x0))
    half = (length / 2 + wall.thickness / 2, wall.thickness / 2, wall.height / 2)
    return (
        f'    <geom name="wall{index}" class="wall" size="{_f(half)}" '
        f'pos="{_f(((x0 + x1) / 2, (y0 + y1) / 2, wall.height / 2))}" euler="0 0 {yaw:.6g}"/>'
    )


def _robot(config: EnvConfig) -> str:
    dyn = DYNAMICS[config.physics]
    theta = math.radians(config.camera_pitch_deg)
    cam_z = config.camera_height - WHEEL_RADIUS  # body origin sits at axle height
    cam_axes = _f((0, -1, 0, math.sin(theta), 0, math.cos(theta)))
    mast_top = cam_z - 0.01
    cx, cy, cz = CHASSIS_HALF
    caster_z = -(WHEEL_RADIUS - CASTER_RADIUS)
    front_caster = (
        ""
        if dyn.front_caster_gap is None
        else (
            f'      <geom name="front_caster" class="caster" size="{CASTER_RADIUS}" '
            f'pos="{cx - CASTER_RADIUS:.6g} 0 {caster_z + dyn.front_caster_gap:.6g}"/>'
        )
    )
    if dyn.wheel_collision == "sphere":
        tire = f'class="wheel" type="sphere" size="{WHEEL_RADIUS}" rgba="0 0 0 0"'
        visual = '        <geom name="{side}_wheel_visual" class="wheel_visual"/>\n'  # the drawn tyre
    else:
        tire, visual = 'class="wheel"', ""
    return f"""    <!-- Jetbot-like differential drive: two velocity-controlled wheels and a passive caster -->
    <body name="{ROBOT_BODY}" pos="0 0 {WHEEL_RADIUS + 0.002:.6g}" childclass="robot">
      <freejoint name="root"/>
      <geom name="chassis" type="box" size="{_f(CHASSIS_HALF)}" pos="0 0 {cz:.6g}" mass="{dyn.chassis_mass}"
            rgba="0.15 0.15 0.17 1"/>
      <geom name="mast" type="box" size="0.01 0.01 {mast_top / 2:.6g}" pos="0.05 0 {mast_top / 2:.6g}"
            mass="0.02" rgba="0.2 0.2 0.2 1"/>
      <geom name="caster" class="caster" size="{CASTER_RADIUS}" pos="{-cx + CASTER_RADIUS:.6g} 0 {caster_z:.6g}"/>
{front_caster}
      <camera name="{EGO_CAMERA}" pos="0.06 0 {cam_z:.6g}" xyaxes="{cam_axes}" fovy="{config.camera_fovy_deg:.6g}"/>
      <body name="left_wheel" pos="{dyn.wheel_x:.6g} {WHEEL_TRACK / 2:.6g} 0">
        <joint name="{LEFT_WHEEL_JOINT}" class="wheel"/>
        <geom name="left_wheel_tire" {tire}/>
{visual.format(side="left")}      </body>
      <body name="right_wheel" pos="{dyn.wheel_x:.6g} {-WHEEL_TRACK / 2:.6g} 0">
        <joint name="{RIGHT_WHEEL_JOINT}" class="wheel"/>
        <geom name="right_wheel_tire" {tire}/>
{visual.format(side="right")}      </body>
    </body>"""


def build_room_xml(spec: RoomSpec, config: EnvConfig) -> str:
    """MJCF for ``spec`` with the robot at the spec's start (the env sets the yaw on reset)."""
    app = spec.appearance
    quality = RENDER_PRESETS[config.render_preset]
    x0, y0, x1, y1 = spec.bounds
    span = max(x1 - x0, y1 - y0) + 1.5
    lights = "\n".join(
        f'    <light name="light{i}" pos="{_f(lt.pos)}" dir="{_f(lt.dir)}" diffuse="{_f(lt.diffuse)}" '
        f'directional="{"true" if lt.directional else "false"}" castshadow="{"true" if lt.cast_shadow else "false"}"/>'
        for i, lt in enumerate(spec.lights)
    )
    materials = "\n".join(
        f'    <material name="mat_{o.name}" rgba="{_f(o.rgba)}" specular="0.3" shininess="0.3"/>'
        for o in spec.objects + spec.clutter
    )
    walls = "\n".join(_wall_geom(i, w) for i, w in enumerate(spec.walls))
    objects = "\n".join(_object_body(o, "target") for o in spec.objects)
    clutter = "\n".join(_object_body(o, "clutter") for o in spec.clutter)
    timestep = config.physics_dt / config.substeps
    return f"""<mujoco model={quoteattr(spec.name)}>
  <!-- Generated by recorders.sim.mjcf from {spec.source}. Units: metres, kilograms, seconds, radians. -->
  <compiler angle="degree" autolimits="true"/>
  <!-- physics_dt={config.physics_dt:.6g} s split into {config.substeps} MuJoCo steps; implicitfast keeps the
       stiff wheel velocity loop stable. -->
  <option timestep="{timestep:.8g}" integrator="implicitfast" cone="pyramidal"/>
  <visual>
    <quality shadowsize="{quality["shadowsize"]}" offsamples="{quality["offsamples"]}"/>
    <headlight ambient="{_f(app.ambient)}" diffuse="{_f(app.headlight)}" specular="0 0 0"/>
    <global offwidth="{max(config.image_size[1], 640)}" offheight="{max(config.image_size[0], 640)}"/>
    <map znear="0.01" zfar="40"/>
  </visual>
  <default>
    <default class="robot">
      <geom contype="{FLOOR | OBSTACLE}" conaffinity="0" group="1" friction="1.0 0.005 0.0001"/>
      <default class="wheel">
        <joint type="hinge" axis="0 1 0" armature="{WHEEL_ARMATURE}" damping="0"/>
        <geom type="cylinder" size="{WHEEL_RADIUS} {WHEEL_HALF_WIDTH}" euler="90 0 0" mass="{WHEEL_MASS}"
              rgba="0.05 0.05 0.05 1" friction="1.2 0.005 0.0001"/>
      </default>
      <default class="wheel_visual">
        <geom type="cylinder" size="{WHEEL_RADIUS} {WHEEL_HALF_WIDTH}" euler="90 0 0" contype="0" conaffinity="0"
              mass="0" rgba="0.05 0.05 0.05 1"/>
      </default>
      <default class="caster">
        <geom type="sphere" condim="1" priority="{DYNAMICS[config.physics].caster_priority}" mass="0.01"
              rgba="0.6 0.6 0.6 1"/>
      </default>
    </default>
    <default class="obstacle">
      <geom contype="0" conaffinity="{OBSTACLE}" condim="3"/>
    </default>
    <default class="wall">
      <geom type="box" contype="0" conaffinity="{OBSTACLE}" material="wall"/>
    </default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="2"/>
    </default>
    <default class="wheel_motor">
      <!-- torque = kv * (target - qdot), target clamped to the velocity limit. physics v1: a DC gear motor, kv =
           stall torque / limit, so it never drives a wheel past the limit; v0: a stiff servo (kv 10). -->
      <velocity kv="{config.resolved_wheel_damping:.6g}" forcerange="{-WHEEL_TORQUE_LIMIT} {WHEEL_TORQUE_LIMIT}" ctrlrange="{-config.wheel_velocity_limit:.6g} {config.wheel_velocity_limit:.6g}"/>
    </default>
  </default>
  <asset>
    <texture name="floor" type="2d" builtin="{app.floor_texture}" rgb1="{_f(app.floor_rgb1)}" rgb2="{_f(app.floor_rgb2)}"
             width="256" height="256"/>
    <material name="floor" texture="floor" texrepeat="{app.floor_repeat:.6g} {app.floor_repeat:.6g}" texuniform="true"
             />
    <texture name="wall" type="2d" builtin="{app.wall_texture}" rgb1="{_f(app.wall_rgb1)}" rgb2="{_f(app.wall_rgb2)}"
             width="128" height="128"/>
    <material name="wall" texture="wall" texrepeat="2 2" texuniform="true"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.9 0.9 0.92" rgb2="0.6 0.6 0.65" width="64" height="64"/>
{materials}
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="{span:.6g} {span:.6g} 1" pos="{_f(spec.center)} 0" material="floor"
          contype="0" conaffinity="{FLOOR}"/>
{lights}
{walls}
{objects}
{clutter}
{_robot(config)}
  </worldbody>
  <actuator>
    <velocity name="left_wheel_motor" class="wheel_motor" joint="{LEFT_WHEEL_JOINT}"/>
    <velocity name="right_wheel_motor" class="wheel_motor" joint="{RIGHT_WHEEL_JOINT}"/>
  </actuator>
</mujoco>
"""
