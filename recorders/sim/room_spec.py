"""Room specifications: rooms are data (one TOML file per room), validated on load.

A spec lists the navigable bounds, the fixed start, walls, target objects (category, colour name, pose,
parts, target points), non-target clutter, lights and textures. ``mjcf.build_room_xml`` turns a spec
into MJCF; adding a room is adding a spec file under ``recorders/sim/rooms/``.

Every validation error names the spec file and the field, what was found and what was expected.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

ROOMS_DIR = Path(__file__).parent / "rooms"
PART_TYPES = ("box", "cylinder", "sphere")


class RoomSpecError(ValueError):
    """A room spec is missing a field or holds a value outside what is allowed."""


@dataclass(frozen=True)
class Part:
    """One primitive of an object, in the object's frame (metres). ``size`` is MuJoCo's half-sizes:
    box (hx, hy, hz); cylinder (radius, half-height); sphere (radius,)."""

    type: str
    size: tuple[float, ...]
    pos: tuple[float, float, float]
    rgba: tuple[float, float, float, float] | None = None
    collide: bool = True
    euler_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)  # part orientation in the object frame


@dataclass(frozen=True)
class RoomObject:
    name: str  # unique id within the room, e.g. "red_chair"; targets are addressed by it
    category: str  # "chair"
    color: str  # colour name used in prompts, "red"
    rgba: tuple[float, float, float, float]
    pos: tuple[float, float]
    yaw: float  # radians
    parts: tuple[Part, ...]
    targets: tuple[tuple[float, float], ...] = ()  # goal variants (x, y); empty for clutter

    @property
    def label(self) -> str:
        return f"{self.color} {self.category.replace('_', ' ')}"


@dataclass(frozen=True)
class Wall:
    start: tuple[float, float]
    end: tuple[float, float]
    thickness: float
    height: float


@dataclass(frozen=True)
class Light:
    pos: tuple[float, float, float]
    dir: tuple[float, float, float]
    diffuse: tuple[float, float, float]
    directional: bool
    cast_shadow: bool


@dataclass(frozen=True)
class Appearance:
    floor_rgb1: tuple[float, float, float]
    floor_rgb2: tuple[float, float, float]
    floor_texture: str  # MuJoCo builtin: "checker" | "gradient" | "flat"
    floor_repeat: float  # texture repeats per metre
    wall_rgb1: tuple[float, float, float]
    wall_rgb2: tuple[float, float, float]
    wall_texture: str
    ambient: tuple[float, float, float]  # headlight ambient, the "dome" part of the lighting
    headlight: tuple[float, float, float]  # headlight diffuse


@dataclass(frozen=True)
class RoomSpec:
    name: str
    description: str
    bounds: tuple[float, float, float, float]  # (x_min, y_min, x_max, y_max), navigable region
    start: tuple[float, float]
    walls: tuple[Wall, ...]
    objects: tuple[RoomObject, ...]  # the navigable targets
    clutter: tuple[RoomObject, ...]
    lights: tuple[Light, ...]
    appearance: Appearance
    source: str  # the file it came from, for error messages
    digest: str = field(default="", compare=False)  # sha256 of the file, keys caches

    @property
    def center(self) -> tuple[float, float]:
        x0, y0, x1, y1 = self.bounds
        return ((x0 + x1) / 2.0, (y0 + y1) / 2.0)

    @property
    def goal_names(self) -> tuple[str, ...]:
        return tuple(o.name for o in self.objects)

    def object(self, name: str) -> RoomObject:
        for obj in self.objects:
            if obj.name == name:
                return obj
        raise KeyError(f"{self.source}: unknown goal {name!r}; expected one of: {', '.join(self.goal_names)}")

    @property
    def categories(self) -> tuple[str, ...]:
        return tuple(sorted({o.category for o in self.objects}))


def available_rooms() -> tuple[str, ...]:
    return tuple(sorted(p.stem for p in ROOMS_DIR.glob("*.toml")))


def load_toml_room(room: str | Path) -> RoomSpec:
    """A fixed room from its TOML spec: by name (``"room_a"``, ``"room_b"``) or by path to a ``.toml`` file.
    ``rooms.load_room`` also generates procedural rooms."""
    path = Path(room)
    if path.suffix != ".toml":
        path = ROOMS_DIR / f"{room}.toml"
        if not path.exists():
            raise RoomSpecError(
                f"unknown room {str(room)!r}: no spec file {path}; "
                f"expected one of: {', '.join(available_rooms())} or a path to a .toml spec"
            )
    if not path.exists():
        raise RoomSpecError(f"{path}: room spec file does not exist")
    raw_bytes = path.read_bytes()
    try:
        raw = tomllib.loads(raw_bytes.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise RoomSpecError(f"{path}: not valid TOML: {exc}") from exc
    spec = _Parser(str(path)).room(raw)
    return RoomSpec(**{**spec.__dict__, "digest": hashlib.sha256(raw_bytes).hexdigest()})


class _Parser:
    """Reads the raw TOML tables into dataclasses, naming ``file: field`` on every error."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, where: str, msg: str) -> RoomSpecError:
        return RoomSpecError(f"{self.source}: {where}: {msg}")

    def get(self, table: dict, key: str, where: str, default=...):
        if key in table:
            return table[key]
        if default is ...:
            raise self.fail(f"{where}.{key}" if where else key, "missing required field")
        return default

    def number(self, value, where: str, *, positive: bool = False, nonneg: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise self.fail(where, f"expected a finite number, found {value!r}")
        if positive and value <= 0:
            raise self.fail(where, f"expected a positive number, found {value!r}")
        if nonneg and value < 0:
            raise self.fail(where, f"expected a number >= 0, found {value!r}")
        return float(value)

    def vector(self, value, n: int | tuple[int, ...], where: str, **kw) -> tuple[float, ...]:
        sizes = (n,) if isinstance(n, int) else n
        if not isinstance(value, list | tuple) or len(value) not in sizes:
            raise self.fail(where, f"expected a list of {' or '.join(map(str, sizes))} numbers, found {value!r}")
        return tuple(self.number(v, f"{where}[{i}]", **kw) for i, v in enumerate(value))

    def color(self, value, where: str) -> tuple[float, ...]:
        rgba = self.vector(value, (3, 4), where)
        if any(not 0.0 <= c <= 1.0 for c in rgba):
            raise self.fail(where, f"expected colour components in [0, 1], found {list(value)}")
        return rgba if len(rgba) == 4 else (*rgba, 1.0)

    def string(self, value, where: str) -> str:
        if not isinstance(value, str) or not value.strip():
            raise self.fail(where, f"expected a non-empty string, found {value!r}")
        return value

    def room(self, raw: dict) -> RoomSpec:
        name = self.string(self.get(raw, "name", ""), "name")
        bounds = self.vector(self.get(raw, "bounds", ""), 4, "bounds")
        if not (bounds[0] < bounds[2] and bounds[1] < bounds[3]):
            raise self.fail("bounds", f"expected x_min < x_max and y_min < y_max, found {list(bounds)}")
        self.bounds = bounds
        start = self.vector(self.get(raw, "start", ""), 2, "start")
        self.inside(start, "start")
        walls = tuple(self.wall(w, f"walls[{i}]") for i, w in enumerate(self.get(raw, "walls", "", [])))
        objects = tuple(self.obj(o, f"objects[{i}]", target=True) for i, o in enumerate(self.get(raw, "objects", "")))
        if not objects:
            raise self.fail("objects", "expected at least one target object")
        clutter = tuple(
            self.obj(o, f"clutter[{i}]", target=False) for i, o in enumerate(self.get(raw, "clutter", "", []))
        )
        seen: dict[str, str] = {}
        for i, obj in enumerate(objects + clutter):
            where = f"objects[{i}].name" if i < len(objects) else f"clutter[{i - len(objects)}].name"
            if obj.name in seen:
                raise self.fail(where, f"duplicate name {obj.name!r} (also at {seen[obj.name]})")
            seen[obj.name] = where
        lights = tuple(self.light(x, f"lights[{i}]") for i, x in enumerate(self.get(raw, "lights", "")))
        if not lights:
            raise self.fail("lights", "expected at least one light")
        return RoomSpec(
            name=name,
            description=str(raw.get("description", "")),
            bounds=bounds,  # type: ignore[arg-type]
            start=start,  # type: ignore[arg-type]
            walls=walls,
            objects=objects,
            clutter=clutter,
            lights=lights,
            appearance=self.appearance(self.get(raw, "appearance", "")),
            source=self.source,
        )

    def inside(self, point: tuple[float, ...], where: str) -> None:
        x0, y0, x1, y1 = self.bounds
        if not (x0 <= point[0] <= x1 and y0 <= point[1] <= y1):
            raise self.fail(
                where, f"point {list(point)} lies outside the bounds (x_min, y_min, x_max, y_max) = {list(self.bounds)}"
            )

    def wall(self, raw: dict, where: str) -> Wall:
        return Wall(
            start=self.vector(self.get(raw, "from", where), 2, f"{where}.from"),  # type: ignore[arg-type]
            end=self.vector(self.get(raw, "to", where), 2, f"{where}.to"),  # type: ignore[arg-type]
            thickness=self.number(raw.get("thickness", 0.1), f"{where}.thickness", positive=True),
            height=self.number(raw.get("height", 2.5), f"{where}.height", positive=True),
        )

    def obj(self, raw: dict, where: str, *, target: bool) -> RoomObject:
        name = self.string(self.get(raw, "name", where), f"{where}.name")
        rgba = self.color(self.get(raw, "rgba", where), f"{where}.rgba")
        pos = self.vector(self.get(raw, "pos", where), 2, f"{where}.pos")
        parts_raw = self.get(raw, "parts", where)
        if not isinstance(parts_raw, list) or not parts_raw:
            raise self.fail(f"{where}.parts", f"expected a non-empty list of parts, found {parts_raw!r}")
        parts = tuple(self.part(p, f"{where}.parts[{i}]") for i, p in enumerate(parts_raw))
        targets: tuple[tuple[float, float], ...] = ()
        if target:
            raw_targets = raw.get("targets", [list(pos)])
            if not isinstance(raw_targets, list) or not raw_targets:
                raise self.fail(f"{where}.targets", f"expected a non-empty list of [x, y], found {raw_targets!r}")
            targets = tuple(
                self.vector(t, 2, f"{where}.targets[{i}]")
                for i, t in enumerate(raw_targets)  # type: ignore[misc]
            )
            for i, t in enumerate(targets):
                self.inside(t, f"{where}.targets[{i}]")
        return RoomObject(
            name=name,
            category=self.string(
                self.get(raw, "category", where, "clutter" if not target else ...), f"{where}.category"
            ),
            color=self.string(self.get(raw, "color", where, "" if not target else ...) or "plain", f"{where}.color"),
            rgba=rgba,  # type: ignore[arg-type]
            pos=pos,  # type: ignore[arg-type]
            yaw=math.radians(self.number(raw.get("yaw_deg", 0.0), f"{where}.yaw_deg")),
            parts=parts,
            targets=targets,
        )

    def part(self, raw: dict, where: str) -> Part:
        kind = self.get(raw, "type", where)
        if kind not in PART_TYPES:
            raise self.fail(f"{where}.type", f"expected one of {list(PART_TYPES)}, found {kind!r}")
        n_size = {"box": 3, "cylinder": 2, "sphere": 1}[kind]
        size = self.vector(self.get(raw, "size", where), n_size, f"{where}.size", positive=True)
        rgba = raw.get("rgba")
        return Part(
            type=kind,
            size=size,
            pos=self.vector(raw.get("pos", [0.0, 0.0, size[-1]]), 3, f"{where}.pos"),  # type: ignore[arg-type]
            rgba=None if rgba is None else self.color(rgba, f"{where}.rgba"),  # type: ignore[arg-type]
            collide=bool(raw.get("collide", True)),
            euler_deg=self.vector(raw.get("euler_deg", [0.0, 0.0, 0.0]), 3, f"{where}.euler_deg"),  # type: ignore[arg-type]
        )

    def light(self, raw: dict, where: str) -> Light:
        return Light(
            pos=self.vector(self.get(raw, "pos", where), 3, f"{where}.pos"),  # type: ignore[arg-type]
            dir=self.vector(raw.get("dir", [0.0, 0.0, -1.0]), 3, f"{where}.dir"),  # type: ignore[arg-type]
            diffuse=self.vector(raw.get("diffuse", [0.6, 0.6, 0.6]), 3, f"{where}.diffuse", nonneg=True),  # type: ignore[arg-type]
            directional=bool(raw.get("directional", False)),
            cast_shadow=bool(raw.get("cast_shadow", True)),
        )

    def appearance(self, raw: dict) -> Appearance:
        w = "appearance"
        textures = ("checker", "gradient", "flat")
        floor_tex = raw.get("floor_texture", "checker")
        wall_tex = raw.get("wall_texture", "flat")
        for key, value in (("floor_texture", floor_tex), ("wall_texture", wall_tex)):
            if value not in textures:
                raise self.fail(f"{w}.{key}", f"expected one of {list(textures)}, found {value!r}")
        rgb = lambda key, default: self.color(raw.get(key, default), f"{w}.{key}")[:3]  # noqa: E731
        return Appearance(
            floor_rgb1=rgb("floor_rgb1", [0.55, 0.42, 0.3]),  # type: ignore[arg-type]
            floor_rgb2=rgb("floor_rgb2", [0.5, 0.38, 0.27]),  # type: ignore[arg-type]
            floor_texture=floor_tex,
            floor_repeat=self.number(raw.get("floor_repeat", 1.0), f"{w}.floor_repeat", positive=True),
            wall_rgb1=rgb("wall_rgb1", [0.85, 0.85, 0.8]),  # type: ignore[arg-type]
            wall_rgb2=rgb("wall_rgb2", [0.8, 0.8, 0.75]),  # type: ignore[arg-type]
            wall_texture=wall_tex,
            ambient=rgb("ambient", [0.25, 0.25, 0.25]),  # type: ignore[arg-type]
            headlight=rgb("headlight", [0.2, 0.2, 0.2]),  # type: ignore[arg-type]
        )
