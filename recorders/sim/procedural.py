"""Procedural rooms: a seeded generator that returns the same ``RoomSpec`` the TOML loader returns.

``generate_room(seed)`` draws a rectangular room (size from ranges), 0-2 partition walls each with an
opening, furniture from the object catalogue (``catalogue.toml``: category, template, size jitter,
palette colour), clutter, floor/wall textures and lights, then a start. It reads the catalogue only,
never a room spec (Room B stays held out from everything that trains). Every room is validated on
the compiled MuJoCo model with the exact geodesic (``geodesic.py``): the start is clear, every target's
success region is reachable from it, and a random start exists for every goal (the start region is not
empty); a room that fails is drawn again from the same generator, so a seed always gives one room.

Its digest (the fingerprint that keys the occupancy, k-means and geodesic caches) is the sha256 of its
TOML text (``room_writer.room_to_toml``): the same room read back from a file has the same digest.
``load_room("procedural:<seed>")`` and ``EnvConfig.room = "procedural:<seed>"`` use it with the default
``RoomGenConfig``.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import math
from dataclasses import dataclass, replace

import numpy as np

from .catalogue import Catalogue, Category, load_catalogue
from .config import EnvConfig
from .geodesic import obstacle_footprints, visibility_graph
from .mjcf import build_room_xml
from .room_spec import Appearance, Light, Part, RoomObject, RoomSpec, RoomSpecError, Wall
from .room_writer import room_to_toml
from .spec_geometry import footprints, safe_goal
from .start_pose import StartPoseError, random_start

log = logging.getLogger(__name__)

PREFIX = "procedural:"
WALL_THICKNESS = 0.1  # m; outer walls' inner faces sit WALL_OFFSET outside the bounds (as Room A's)
WALL_OFFSET = 0.1
WALL_HEIGHT = 2.5


class RoomGenerationError(ValueError):
    """No valid room came out of the allowed attempts."""


@dataclass(frozen=True)
class RoomGenConfig:
    """Ranges the generator draws from. Fields a user most often changes: the size ranges and counts."""

    width_range: tuple[float, float] = (6.0, 11.0)  # m, x extent of the navigable bounds (Room A: 10.75)
    depth_range: tuple[float, float] = (5.0, 8.0)  # m, y extent (Room A: 7.14)
    partitions_range: tuple[int, int] = (0, 2)  # partition walls across the room (x = const), inclusive
    opening_range: tuple[float, float] = (1.4, 2.6)  # m, opening per partition (Room A: 2.5)
    min_zone_width: float = 2.0  # m, least width between partitions and the outer walls
    targets_range: tuple[int, int] = (8, 16)  # target objects (Room A: 18, Room B: 12), inclusive
    clutter_range: tuple[int, int] = (1, 5)  # clutter items, inclusive
    object_gap: float = 0.45  # m, least gap between object footprints (the robot is 0.24 m wide)
    opening_keepout: float = 1.0  # m each side of an opening kept free of furniture
    place_tries: int = 40  # positions tried per object before it is skipped
    max_attempts: int = 25  # rooms drawn per seed before giving up
    floor_textures: tuple[str, ...] = ("checker", "gradient", "flat")  # MuJoCo builtin textures drawn from
    wall_textures: tuple[str, ...] = ("flat", "gradient")  # the same for the walls
    floor_repeat_choices: tuple[float, ...] = (0.5, 1.0, 2.0)  # floor texture repeats per metre
    ambient_range: tuple[float, float] = (0.2, 0.36)  # headlight ambient, grey (Room A: 0.32)
    headlight_range: tuple[float, float] = (0.08, 0.2)  # headlight diffuse, grey
    sun_range: tuple[float, float] = (0.4, 0.65)  # directional light diffuse
    lamps_range: tuple[int, int] = (1, 2)  # ceiling point lights, inclusive
    lamp_range: tuple[float, float] = (0.18, 0.35)  # their diffuse
    start_clearance: float = 0.35  # m, the spec's fixed start keeps this from every obstacle


def _r(value: float, digits: int = 4) -> float:
    return round(float(value), digits)


def _local_footprint(parts: tuple[Part, ...]):
    """The parts' top-down outline in the object frame (``spec_geometry.footprints``, as ``lcla-browse`` draws it)."""
    import shapely

    probe = RoomObject(
        name="probe", category="probe", color="plain", rgba=(0, 0, 0, 1), pos=(0.0, 0.0), yaw=0.0, parts=parts
    )
    shapes = [
        shapely.Polygon(f["polygon"]) if "polygon" in f else shapely.Point(f["circle"][:2]).buffer(f["circle"][2])
        for f in footprints(probe)
    ]
    return shapely.union_all(shapes).envelope  # its bounding box: furniture is placed by its extent


def _jitter_parts(parts: tuple[Part, ...], scale: np.ndarray) -> tuple[Part, ...]:
    sx, sy, sz = scale
    radial = math.sqrt(sx * sy)
    out = []
    for p in parts:
        if any(p.euler_deg):
            s = float(np.mean(scale))
            size = tuple(_r(v * s) for v in p.size)
        elif p.type == "box":
            size = (_r(p.size[0] * sx), _r(p.size[1] * sy), _r(p.size[2] * sz))
        elif p.type == "cylinder":
            size = (_r(p.size[0] * radial), _r(p.size[1] * sz))
        else:
            size = (_r(p.size[0] * radial),)
        pos = (_r(p.pos[0] * sx), _r(p.pos[1] * sy), _r(p.pos[2] * sz))
        out.append(replace(p, size=size, pos=pos))
    return tuple(out)


class _Layout:
    """One attempt: walls, keep-outs and placed footprints (shapely), drawing from ``rng``."""

    def __init__(self, rng: np.random.Generator, gen: RoomGenConfig, catalogue: Catalogue):
        import shapely

        self.rng, self.gen, self.cat = rng, gen, catalogue
        width, depth = (float(rng.uniform(*r)) for r in (gen.width_range, gen.depth_range))
        self.bounds = (_r(-width / 2, 2), _r(-depth / 2, 2), _r(width / 2, 2), _r(depth / 2, 2))
        x0, y0, x1, y1 = self.bounds
        self.room = shapely.box(x0, y0, x1, y1)
        o = WALL_OFFSET + WALL_THICKNESS / 2
        corners = [(x0 - o, y0 - o), (x1 + o, y0 - o), (x1 + o, y1 + o), (x0 - o, y1 + o)]
        self.walls = [Wall(corners[i], corners[(i + 1) % 4], WALL_THICKNESS, WALL_HEIGHT) for i in range(4)]
        self.blocked: list = []  # footprints (partition walls, opening keep-outs, colliding objects)
        self._partitions()

    def _partitions(self) -> None:
        import shapely

        gen, rng = self.gen, self.rng
        x0, y0, x1, y1 = self.bounds
        most = int((x1 - x0) // gen.min_zone_width) - 1
        count = min(int(rng.integers(gen.partitions_range[0], gen.partitions_range[1] + 1)), max(most, 0))
        if count == 0:
            return
        # Evenly spread positions with jitter, every zone at least min_zone_width wide.
        slack = (x1 - x0) - (count + 1) * gen.min_zone_width
        cuts = np.sort(rng.uniform(0, slack, count)) if slack > 0 else np.zeros(count)
        o = WALL_OFFSET + WALL_THICKNESS / 2
        for k, cut in enumerate(cuts):
            x = _r(x0 + (k + 1) * gen.min_zone_width + cut, 3)
            opening = float(rng.uniform(*gen.opening_range))
            center = float(rng.uniform(y0 + opening / 2 + 0.3, y1 - opening / 2 - 0.3))
            low, high = _r(center - opening / 2, 3), _r(center + opening / 2, 3)
            self.walls += [
                Wall((x, _r(y0 - o, 3)), (x, low), WALL_THICKNESS, WALL_HEIGHT),
                Wall((x, high), (x, _r(y1 + o, 3)), WALL_THICKNESS, WALL_HEIGHT),
            ]
            half = WALL_THICKNESS / 2
            self.blocked += [
                shapely.box(x - half, y0 - o, x + half, low + half),
                shapely.box(x - half, high - half, x + half, y1 + o),
                shapely.box(x - gen.opening_keepout, low, x + gen.opening_keepout, high),
            ]

    def _fits(self, shape, *, collide: bool) -> bool:
        import shapely

        if not self.room.contains(shape):
            return False
        if not collide:
            return True
        return all(shapely.distance(shape, other) >= self.gen.object_gap for other in self.blocked)

    def place(self, name: str, category: Category, target: bool) -> RoomObject | None:
        from shapely import affinity

        rng, cat = self.rng, self.cat
        template = category.templates[int(rng.integers(len(category.templates)))]
        scale = 1.0 + rng.uniform(-cat.size_jitter, cat.size_jitter, 3)
        parts = _jitter_parts(template, scale)
        color_name = category.colors[int(rng.integers(len(category.colors)))]
        rgb = np.clip(np.asarray(cat.colors[color_name]) + rng.uniform(-cat.color_jitter, cat.color_jitter, 3), 0, 1)
        local = _local_footprint(parts)
        ly1 = local.bounds[3]
        collide = any(p.collide for p in parts)
        x0, y0, x1, y1 = self.bounds
        for _ in range(self.gen.place_tries):
            if category.placement in ("wall", "flush"):
                side = int(rng.integers(4))  # 0: north (+y), 1: south, 2: east (+x), 3: west
                yaw_deg = (0.0, 180.0, -90.0, 90.0)[side]
                gap = 0.02 if category.placement == "wall" else 0.0
                back = ly1 + gap  # local +y is the back
                along = float(rng.uniform(0.0, 1.0))
                if side in (0, 1):
                    px = x0 + along * (x1 - x0)
                    py = (y1 - back) if side == 0 else (y0 + back)
                else:
                    py = y0 + along * (y1 - y0)
                    px = (x1 - back) if side == 2 else (x0 + back)
            else:
                yaw_deg = 90.0 * int(rng.integers(4)) + float(rng.uniform(-20.0, 20.0))
                px, py = rng.uniform((x0, y0), (x1, y1))
            yaw_deg, px, py = round(yaw_deg, 1), _r(px, 3), _r(py, 3)
            shape = affinity.translate(affinity.rotate(local, yaw_deg, origin=(0, 0)), px, py)
            if self._fits(shape, collide=collide):
                if collide:
                    self.blocked.append(shape)
                return RoomObject(
                    name=name,
                    category=category.name if target else "clutter",
                    color=color_name if target else "plain",
                    rgba=(*(_r(c, 3) for c in rgb), 1.0),
                    pos=(px, py),
                    yaw=math.radians(yaw_deg),
                    parts=parts,
                    targets=((px, py),) if target else (),
                )
        return None

    def appearance_and_lights(self) -> tuple[Appearance, tuple[Light, ...]]:
        rng, gen = self.rng, self.gen
        floor = rng.uniform(0.25, 0.75, 3)
        wall = rng.uniform(0.55, 0.95, 3)
        wall_tex = gen.wall_textures[int(rng.integers(len(gen.wall_textures)))]
        ambient, head = float(rng.uniform(*gen.ambient_range)), float(rng.uniform(*gen.headlight_range))
        rgb = lambda v: tuple(_r(c, 3) for c in v)  # noqa: E731
        appearance = Appearance(
            floor_rgb1=rgb(floor),
            floor_rgb2=rgb(floor * rng.uniform(0.85, 0.95)),
            floor_texture=gen.floor_textures[int(rng.integers(len(gen.floor_textures)))],
            floor_repeat=float(gen.floor_repeat_choices[int(rng.integers(len(gen.floor_repeat_choices)))]),
            wall_rgb1=rgb(wall),
            wall_rgb2=rgb(wall * (0.9 if wall_tex == "gradient" else 1.0)),
            wall_texture=wall_tex,
            ambient=rgb((ambient,) * 3),
            headlight=rgb((head,) * 3),
        )
        x0, y0, x1, y1 = self.bounds
        sun = float(rng.uniform(*gen.sun_range))
        tint = np.array((1.0, 0.98, 0.92) if rng.uniform() < 0.5 else (0.92, 0.96, 1.0))
        lights = [
            Light(
                pos=(0.0, 0.0, 6.0),
                dir=rgb((*rng.uniform(-0.3, 0.3, 2), -1.0)),
                diffuse=rgb(sun * tint),
                directional=True,
                cast_shadow=True,
            )
        ]
        for _ in range(int(rng.integers(gen.lamps_range[0], gen.lamps_range[1] + 1))):
            px, py = rng.uniform((x0, y0), (x1, y1))
            level = float(rng.uniform(*gen.lamp_range))
            lights.append(
                Light(
                    pos=(_r(px, 2), _r(py, 2), 2.4),
                    dir=(0.0, 0.0, -1.0),
                    diffuse=rgb((level,) * 3),
                    directional=False,
                    cast_shadow=False,
                )
            )
        return appearance, tuple(lights)


def _draw(seed: int, rng: np.random.Generator, gen: RoomGenConfig, catalogue: Catalogue) -> RoomSpec | None:
    layout = _Layout(rng, gen, catalogue)
    wanted = int(rng.integers(gen.targets_range[0], gen.targets_range[1] + 1))
    objects: list[RoomObject] = []
    labels: set[str] = set()
    for _ in range(wanted * 3):
        if len(objects) == wanted:
            break
        category = catalogue.categories[int(rng.integers(len(catalogue.categories)))]
        obj = layout.place("pending", category, target=True)
        if obj is None or f"{obj.color}_{category.name}" in labels:
            continue  # a skipped placement stays blocked: harmless, the floor keeps its gap
        labels.add(f"{obj.color}_{category.name}")
        objects.append(replace(obj, name=f"{obj.color}_{category.name}"))
    if len(objects) < gen.targets_range[0]:
        return None
    clutter: list[RoomObject] = []
    count = int(rng.integers(gen.clutter_range[0], gen.clutter_range[1] + 1))
    for index in rng.permutation(len(catalogue.clutter))[:count]:
        kind = catalogue.clutter[int(index)]
        item = layout.place(kind.name, kind, target=False)
        if item is not None:
            clutter.append(item)
    appearance, lights = layout.appearance_and_lights()
    return RoomSpec(
        name=f"procedural_{seed}",
        description=f"Procedural room, seed {seed}: {len(objects)} targets, "
        f"{len(layout.walls) - 4} partition wall segments.",
        bounds=layout.bounds,
        start=(0.0, 0.0),
        walls=tuple(layout.walls),
        objects=tuple(objects),
        clutter=tuple(clutter),
        lights=lights,
        appearance=appearance,
        source=f"{PREFIX}{seed}",
    )


def _with_digest(spec: RoomSpec) -> RoomSpec:
    return replace(spec, digest=hashlib.sha256(room_to_toml(spec).encode("utf-8")).hexdigest())


def _validated(spec: RoomSpec, rng: np.random.Generator, gen: RoomGenConfig) -> tuple[RoomSpec | None, str]:
    """The spec with a clear start, or None and why it failed."""
    import mujoco

    cfg = EnvConfig()
    model = mujoco.MjModel.from_xml_string(build_room_xml(spec, cfg))
    import shapely

    obstacles = shapely.union_all(obstacle_footprints(model, cfg.obstacle_height, spec.source))
    x0, y0, x1, y1 = spec.bounds
    candidates = rng.uniform((x0, y0), (x1, y1), size=(256, 2))
    clear = shapely.distance(obstacles, shapely.points(candidates)) >= gen.start_clearance
    if not clear.any():
        return None, "no clear start position"
    # The start closest to the room centre among clear candidates: open floor, short routes everywhere.
    pick = candidates[clear][np.argmin(np.linalg.norm(candidates[clear] - spec.center, axis=1))]
    spec = _with_digest(replace(spec, start=(_r(pick[0], 3), _r(pick[1], 3))))
    graph = visibility_graph(spec, model, cfg.robot_radius, cfg.obstacle_height)
    start = np.asarray(spec.start)
    # No cap on the start's geodesic here: it would change which candidates the generator's draws keep, hence
    # every later draw and the rooms themselves (their digests); the env's own random starts are capped.
    probe = replace(cfg, start_max_tries=256, start_max_path_fraction=None)
    for obj in spec.objects:
        goal = safe_goal(np.asarray(obj.targets[0]), spec, cfg)
        if not math.isfinite(graph.distance(start, goal, cfg.success_distance)):
            return None, f"{obj.name} unreachable from the start"
        try:
            random_start(rng, spec, obj.name, graph, probe, lambda t: safe_goal(t, spec, cfg))
        except StartPoseError:
            return None, f"no random start for {obj.name}"
    return spec, ""


def generate_room(seed: int, config: RoomGenConfig | None = None, catalogue: Catalogue | None = None) -> RoomSpec:
    """The procedural room of ``seed`` (deterministic: the same seed, config and catalogue give the same
    spec, digest included)."""
    gen = config or RoomGenConfig()
    catalogue = catalogue or load_catalogue()
    rng = np.random.default_rng([seed, 0x1C1A])
    reasons = []
    for attempt in range(gen.max_attempts):
        spec = _draw(seed, rng, gen, catalogue)
        if spec is None:
            reasons.append("too few targets placed")
            continue
        spec, why = _validated(spec, rng, gen)
        if spec is not None:
            if attempt:
                log.info("procedural room %d: valid after %d redraws (%s)", seed, attempt, "; ".join(reasons))
            return spec
        reasons.append(why)
    raise RoomGenerationError(
        f"{PREFIX}{seed}: no valid room in {gen.max_attempts} attempts ({'; '.join(reasons[-3:])}); "
        "expected wider RoomGenConfig ranges or fewer targets"
    )


@functools.lru_cache(maxsize=64)
def procedural_room(seed: int) -> RoomSpec:
    """``generate_room`` with the defaults, memoised (env, prompts and recording all load the room)."""
    return generate_room(seed)


def parse_procedural(room: str) -> int | None:
    """The seed of ``"procedural:<seed>"``, None for any other room name; a bad seed is an error."""
    if not room.startswith(PREFIX):
        return None
    text = room[len(PREFIX) :]
    if not text.isdigit():
        raise RoomSpecError(
            f"room {room!r}: expected 'procedural:<seed>' with a non-negative integer seed, found {text!r}"
        )
    return int(text)
