"""A ``RoomSpec`` as TOML text in the room-spec format, so ``load_room`` reads back the same spec.

The inverse of ``room_spec.load_room`` (written with ``tomli_w``, the maintained TOML writer; the standard
library only reads TOML). Every optional field is written explicitly, so a file holds the whole room.
"""

from __future__ import annotations

import math

from .room_spec import Part, RoomObject, RoomSpec


def _part(part: Part) -> dict:
    out: dict = {"type": part.type, "size": list(part.size), "pos": list(part.pos)}
    if part.rgba is not None:
        out["rgba"] = list(part.rgba)
    if not part.collide:
        out["collide"] = False
    if any(part.euler_deg):
        out["euler_deg"] = list(part.euler_deg)
    return out


def _object(obj: RoomObject, *, target: bool) -> dict:
    out: dict = {
        "name": obj.name,
        "category": obj.category,
        "color": obj.color,
        "rgba": list(obj.rgba),
        "pos": list(obj.pos),
        "yaw_deg": round(math.degrees(obj.yaw), 9),
    }
    if target:
        out["targets"] = [list(t) for t in obj.targets]
    out["parts"] = [_part(p) for p in obj.parts]
    return out


def room_to_dict(spec: RoomSpec) -> dict:
    app = spec.appearance
    return {
        "name": spec.name,
        "description": spec.description,
        "bounds": list(spec.bounds),
        "start": list(spec.start),
        "appearance": {
            "floor_texture": app.floor_texture,
            "floor_rgb1": list(app.floor_rgb1),
            "floor_rgb2": list(app.floor_rgb2),
            "floor_repeat": app.floor_repeat,
            "wall_texture": app.wall_texture,
            "wall_rgb1": list(app.wall_rgb1),
            "wall_rgb2": list(app.wall_rgb2),
            "ambient": list(app.ambient),
            "headlight": list(app.headlight),
        },
        "lights": [
            {
                "pos": list(lt.pos),
                "dir": list(lt.dir),
                "diffuse": list(lt.diffuse),
                "directional": lt.directional,
                "cast_shadow": lt.cast_shadow,
            }
            for lt in spec.lights
        ],
        "walls": [
            {"from": list(w.start), "to": list(w.end), "thickness": w.thickness, "height": w.height} for w in spec.walls
        ],
        "objects": [_object(o, target=True) for o in spec.objects],
        "clutter": [_object(o, target=False) for o in spec.clutter],
    }


def room_to_toml(spec: RoomSpec) -> str:
    """TOML text of ``spec``. No comments: a procedural room's digest is the hash of exactly this text, so
    the file ``lcla-room`` writes loads back with the same digest (and the same cache entries)."""
    import tomli_w

    return tomli_w.dumps(room_to_dict(spec))
