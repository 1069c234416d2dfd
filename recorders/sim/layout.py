"""The room's geometry for a dataset's meta (``meta/lcla_room.json``): everything ``lcla-browse`` draws
on the top-down map, from the env's room spec and static map."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from lcla_data import schema

from .env import ObjectNavEnv, safe_goal


def footprints(obj: Any) -> list[dict[str, Any]]:
    """Top-down outlines of an object's parts in world coordinates: polygons (boxes) and circles."""
    out = []
    c, s = math.cos(obj.yaw), math.sin(obj.yaw)
    for part in obj.parts:
        px, py = obj.pos[0] + c * part.pos[0] - s * part.pos[1], obj.pos[1] + s * part.pos[0] + c * part.pos[1]
        if part.type == "box":
            yaw = obj.yaw + math.radians(part.euler_deg[2])
            cy, sy = math.cos(yaw), math.sin(yaw)
            hx, hy = part.size[0], part.size[1]
            corners = [(px + cy * dx - sy * dy, py + sy * dx + cy * dy)
                       for dx, dy in ((hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy))]
            out.append({"polygon": [[round(x, 4), round(y, 4)] for x, y in corners]})
        else:
            out.append({"circle": [round(px, 4), round(py, 4), part.size[0]]})
    return out


def room_layout(env: ObjectNavEnv) -> dict[str, Any]:
    """Everything ``lcla-browse`` draws on the top-down map, from the env's room spec."""
    spec, cfg = env.spec_room, env.config
    goals = []
    for index, obj in enumerate(spec.objects):
        variants = [safe_goal(np.asarray(t, float), spec, cfg).round(4).tolist() for t in obj.targets]
        goals.append({"index": index, "name": obj.name, "label": obj.label, "positions": variants})
    return {
        "room": spec.name, "source_digest": spec.digest, "bounds": list(spec.bounds), "start": list(spec.start),
        "walls": [{"from": list(w.start), "to": list(w.end), "thickness": w.thickness} for w in spec.walls],
        "objects": [{"name": o.name, "label": o.label, "rgba": list(o.rgba), "pos": list(o.pos),
                     "footprint": footprints(o)} for o in spec.objects],
        "clutter": [{"name": o.name, "label": o.name.replace("_", " "), "rgba": list(o.rgba), "pos": list(o.pos),
                     "footprint": footprints(o)} for o in spec.clutter],
        "obstacle_clusters": np.asarray(env.map.clusters).round(4).tolist(),
        "goals": goals,
        "success_distance": cfg.success_distance,
        "fps": schema.FPS,
    }
