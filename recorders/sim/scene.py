"""A room's compiled scene: the one set-up of a MuJoCo model that the env and the corpus views share.

``Scene(spec, config)`` compiles ``build_room_xml(spec, config)`` (the env's model) and keeps

* the model handles: the robot body, the ego camera, the wheels' velocity dofs, which geoms are the robot's and
  which are obstacles (``mjcf.OBSTACLE``), each room object's geoms and material;
* the model's authored appearance (camera position, lights, headlight, geom and material colours), so every
  perturbation is applied to the authored values and none compounds over resets.

Its setters are the perturbations: ``place_robot`` (x, y, yaw on the floor), ``set_light_scale`` (every light and
the headlight; ``EnvConfig.light_level``'s factor), ``set_camera_height_offset`` (``EnvConfig.camera_height_offset``)
and ``restore_appearance`` (colours and materials back to the authored ones before a reset's randomisation).
``ObjectNavEnv`` and ``models.pretraining.views.RoomViewer`` both use it.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from .config import EnvConfig
from .mjcf import (
    EGO_CAMERA,
    LEFT_WHEEL_JOINT,
    OBSTACLE,
    RIGHT_WHEEL_JOINT,
    ROBOT_BODY,
    WHEEL_RADIUS,
    build_room_xml,
    object_geom_name,
)
from .room_spec import RoomObject, RoomSpec

# The free joint's height when the robot is placed: wheels 0.5 mm above the floor, where they settle in a step.
ROBOT_PLACE_HEIGHT = WHEEL_RADIUS + 0.0005  # m


class Scene:
    """The compiled model and data of ``spec`` under ``config``, its handles and its authored appearance."""

    def __init__(self, spec: RoomSpec, config: EnvConfig):
        self.model = mujoco.MjModel.from_xml_string(build_room_xml(spec, config))
        self.data = mujoco.MjData(self.model)
        m = self.model
        # --- handles
        self.robot_body = m.body(ROBOT_BODY).id
        self.camera = m.camera(EGO_CAMERA).id
        self.wheel_dofs = np.array(  # qvel indices of the left and right wheel
            [m.jnt_dofadr[m.joint(LEFT_WHEEL_JOINT).id], m.jnt_dofadr[m.joint(RIGHT_WHEEL_JOINT).id]]
        )
        self.obstacle_geoms = (m.geom_conaffinity & OBSTACLE) != 0  # (ngeom,) bool: walls, objects, clutter
        self.robot_geoms = m.body_rootid[m.geom_bodyid] == self.robot_body  # (ngeom,) bool
        self.objects: tuple[RoomObject, ...] = spec.objects + spec.clutter
        self.object_geoms: dict[str, np.ndarray] = {}  # object name -> its geom ids, in ``objects`` order
        self.object_materials: dict[str, int] = {}  # object name -> its material id
        for obj in self.objects:
            self.object_geoms[obj.name] = np.array([m.geom(object_geom_name(obj, i)).id for i in range(len(obj.parts))])
            self.object_materials[obj.name] = m.material(f"mat_{obj.name}").id
        # --- the authored appearance, what every perturbation starts from
        self.camera_pos0 = m.cam_pos[self.camera].copy()
        self.light_diffuse0 = m.light_diffuse.copy()
        self.light_specular0 = m.light_specular.copy()
        self.headlight0 = (m.vis.headlight.ambient.copy(), m.vis.headlight.diffuse.copy())  # (ambient, diffuse)
        self.geom_rgba0 = m.geom_rgba.copy()
        self.mat_rgba0 = m.mat_rgba.copy()
        self.mat_props0 = (m.mat_specular.copy(), m.mat_shininess.copy(), m.mat_reflectance.copy())

    def place_robot(self, x: float, y: float, yaw: float) -> None:
        """Put the robot's free joint at (x, y) on the floor, heading ``yaw`` (rad, world frame); velocities and
        the derived quantities are the caller's (``mj_resetData``, ``mj_forward``)."""
        d = self.data
        d.qpos[0:3] = (x, y, ROBOT_PLACE_HEIGHT)
        d.qpos[3:7] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))

    def restore_appearance(self) -> None:
        """Geom colours, material colours and the classic renderer's material properties back to the authored."""
        m = self.model
        m.geom_rgba[:] = self.geom_rgba0
        m.mat_rgba[:] = self.mat_rgba0
        m.mat_specular[:], m.mat_shininess[:], m.mat_reflectance[:] = (p.copy() for p in self.mat_props0)

    def set_light_scale(self, scale: float) -> None:
        """Every light's diffuse and specular, the headlight's ambient and diffuse: the authored values x ``scale``."""
        m = self.model
        m.light_diffuse[:] = self.light_diffuse0 * scale
        m.light_specular[:] = self.light_specular0 * scale
        m.vis.headlight.ambient[:] = self.headlight0[0] * scale
        m.vis.headlight.diffuse[:] = self.headlight0[1] * scale

    def set_camera_height_offset(self, offset: float) -> None:
        """The ego camera ``offset`` metres above (below, when negative) its authored position."""
        self.model.cam_pos[self.camera] = self.camera_pos0 + (0.0, 0.0, offset)
