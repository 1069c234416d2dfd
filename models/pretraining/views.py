"""Posed egocentric views of a room with the simulator's privileged view of what they show.

``RoomViewer(spec)`` sets the room up as the env does (``recorders.sim.scene.Scene``: the env's own model, robot
placement, light scale and camera offset) and renders the robot's ego camera from any pose, light scale and camera
height, together with MuJoCo's segmentation rendering (``mujoco.Renderer.enable_segmentation_rendering``: each
pixel's geom id). From the segmentation ``visible_objects`` says which room objects a frame shows, where (left /
ahead / right, from the mean column of their pixels) and how large (near / far, from the pixel fraction). The
pretraining corpus (``corpus.py``) captions frames of procedural rooms from it; the probe (``probe.py``) picks
Room A / Room B frames where the goal is visible and central with it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from recorders.sim.config import EnvConfig
from recorders.sim.geodesic import obstacle_footprints
from recorders.sim.room_spec import RoomObject, RoomSpec
from recorders.sim.scene import Scene

VISIBLE_FRACTION = 0.004  # an object counts as visible from 0.4 % of the pixels (200 of 224^2)
NEAR_FRACTION = 0.06  # "near" from 6 % of the pixels, else "far"
LEFT_EDGE, RIGHT_EDGE = 0.38, 0.62  # mean column (fraction of the width): left / ahead / right


@dataclass(frozen=True)
class Pose:
    """Where the robot stands and how the frame is lit (everything a frame is rendered from)."""

    x: float
    y: float
    yaw: float  # rad, world frame
    camera_height_offset: float = 0.0  # m added to the camera height (the env's perturbation)
    light_scale: float = 1.0  # multiplies every light and the headlight (the env's light_level factor)


@dataclass(frozen=True)
class Visible:
    """One room object in a frame's segmentation."""

    name: str
    category: str
    color: str
    fraction: float  # of the frame's pixels
    column: float  # mean column of its pixels, 0 (left edge) .. 1 (right edge)

    @property
    def where(self) -> str:
        return "on the left" if self.column < LEFT_EDGE else "on the right" if self.column > RIGHT_EDGE else "ahead"

    @property
    def size(self) -> str:
        return "near" if self.fraction >= NEAR_FRACTION else "far"


class RoomViewer:
    """Renders the ego camera of ``spec`` at ``image_size`` (H, W) from any ``Pose``: RGB and segmentation."""

    def __init__(self, spec: RoomSpec, image_size: tuple[int, int] = (224, 224), config: EnvConfig | None = None):
        import mujoco

        self.spec = spec
        self.config = config or EnvConfig()
        self.scene = Scene(spec, self.config)  # the env's set-up: model, handles, authored appearance
        self.model, self.data = self.scene.model, self.scene.data
        m = self.model
        self.objects: tuple[RoomObject, ...] = self.scene.objects
        self.object_geoms: list[np.ndarray] = list(self.scene.object_geoms.values())  # in ``objects`` order
        # geom id -> index into self.objects (+1; 0: not an object: floor, walls, robot)
        self._owner = np.zeros(m.ngeom + 1, dtype=np.int32)
        for index, geoms in enumerate(self.object_geoms):
            self._owner[geoms] = index + 1
        h, w = image_size
        self._rgb = mujoco.Renderer(m, h, w)
        self._seg = mujoco.Renderer(m, h, w)
        self._seg.enable_segmentation_rendering()
        self._footprints = None

    def close(self) -> None:
        self._rgb.close()
        self._seg.close()

    def __enter__(self) -> RoomViewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- free floor
    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Distance (m) from each (x, y) in ``points`` to the nearest obstacle footprint (the geodesic's)."""
        import shapely

        if self._footprints is None:
            self._footprints = shapely.union_all(
                obstacle_footprints(self.model, self.config.obstacle_height, self.spec.source)
            )
        return shapely.distance(self._footprints, shapely.points(np.asarray(points, float).reshape(-1, 2)))

    # --- rendering
    def pose(self, pose: Pose, recolor: dict[int, np.ndarray] | None = None) -> None:
        """Place the robot and set lights, camera height and (``recolor``: object index -> rgb) colours."""
        import mujoco

        scene, m = self.scene, self.model
        scene.place_robot(pose.x, pose.y, pose.yaw)
        scene.set_camera_height_offset(pose.camera_height_offset)
        scene.set_light_scale(pose.light_scale)
        scene.restore_appearance()
        for index, rgb in (recolor or {}).items():
            m.geom_rgba[self.object_geoms[index], :3] = rgb
        mujoco.mj_forward(m, self.data)

    def render(self) -> np.ndarray:
        """The ego camera's RGB frame, uint8 (H, W, 3)."""
        self._rgb.update_scene(self.data, camera=self.scene.camera)
        return self._rgb.render().copy()

    def segmentation(self) -> np.ndarray:
        """Per pixel: the index of the room object it shows (``self.objects``), or -1 (floor, walls, robot)."""
        import mujoco

        self._seg.update_scene(self.data, camera=self.scene.camera)
        seg = self._seg.render()
        ids, kinds = seg[..., 0], seg[..., 1]
        is_geom = (kinds == mujoco.mjtObj.mjOBJ_GEOM) & (ids >= 0)
        owner = np.where(is_geom, self._owner[np.where(is_geom, ids, self.model.ngeom)], 0)
        return owner - 1

    def visible_objects(self, segmentation: np.ndarray, min_fraction: float = VISIBLE_FRACTION) -> list[Visible]:
        """The objects covering at least ``min_fraction`` of the frame, largest first."""
        h, w = segmentation.shape
        counts = np.bincount(segmentation.ravel() + 1, minlength=len(self.objects) + 1)[1:]
        columns = np.bincount(segmentation.ravel() + 1, weights=np.tile(np.arange(w), h), minlength=len(counts) + 1)[1:]
        out = []
        for index in np.nonzero(counts >= min_fraction * h * w)[0]:
            obj = self.objects[index]
            category = obj.category if obj.category != "clutter" else obj.name
            out.append(
                Visible(
                    obj.name,
                    category.replace("_", " "),
                    obj.color,
                    float(counts[index] / (h * w)),
                    float(columns[index] / counts[index] / (w - 1)),
                )
            )
        return sorted(out, key=lambda v: -v.fraction)

    # --- poses
    def aimed_pose(
        self,
        rng: np.random.Generator,
        obj: RoomObject,
        distance: tuple[float, float] = (0.8, 4.5),
        yaw_noise: float = 0.25,
        clearance: float = 0.2,
        tries: int = 40,
    ) -> tuple[float, float, float] | None:
        """(x, y, yaw) on clear floor ``distance`` from ``obj``, looking at it +- ``yaw_noise`` (rad), or None."""
        x0, y0, x1, y1 = self.spec.bounds
        ox, oy = obj.pos
        radius = rng.uniform(*distance, size=tries)
        angle = rng.uniform(-math.pi, math.pi, size=tries)
        points = np.stack([ox + radius * np.cos(angle), oy + radius * np.sin(angle)], axis=1)
        inside = (points[:, 0] > x0) & (points[:, 0] < x1) & (points[:, 1] > y0) & (points[:, 1] < y1)
        if not inside.any():
            return None
        points = points[inside]
        ok = np.nonzero(self.clearance(points) >= clearance)[0]
        if not len(ok):
            return None
        px, py = points[ok[0]]
        yaw = math.atan2(oy - py, ox - px) + float(rng.uniform(-yaw_noise, yaw_noise))
        return float(px), float(py), yaw

    def random_pose(
        self, rng: np.random.Generator, clearance: float = 0.2, tries: int = 64
    ) -> tuple[float, float, float] | None:
        """(x, y, yaw) uniform over clear floor, any heading, or None."""
        x0, y0, x1, y1 = self.spec.bounds
        points = rng.uniform((x0, y0), (x1, y1), size=(tries, 2))
        ok = np.nonzero(self.clearance(points) >= clearance)[0]
        if not len(ok):
            return None
        return float(points[ok[0], 0]), float(points[ok[0], 1]), float(rng.uniform(-math.pi, math.pi))
