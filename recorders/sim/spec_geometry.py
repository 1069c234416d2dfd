"""Top-down geometry read from a room spec alone, before any MuJoCo model is compiled: the outlines of an
object's parts (what ``lcla-browse`` draws, what procedural placement keeps apart) and the safe goal of a
target point (the centre of the success region the env, the random starts and room validation use)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .config import EnvConfig
from .room_spec import RoomSpec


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
            corners = [
                (px + cy * dx - sy * dy, py + sy * dx + cy * dy)
                for dx, dy in ((hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy))
            ]
            out.append({"polygon": [[round(x, 4), round(y, 4)] for x, y in corners]})
        else:
            out.append({"circle": [round(px, 4), round(py, 4), part.size[0]]})
    return out


def safe_goal(target: np.ndarray, spec: RoomSpec, config: EnvConfig) -> np.ndarray:
    """Move ``target`` toward the room centre by ``goal_clearance`` and clamp it to the bounds shrunk by
    ``goal_margin`` (App. "Room bounds and safe goal adjustment")."""
    center = np.asarray(spec.center)
    offset = center - target
    norm = float(np.linalg.norm(offset))
    moved = target + (offset / norm) * min(config.goal_clearance, norm) if norm > 0 else target.copy()
    x0, y0, x1, y1 = spec.bounds
    m = config.goal_margin
    return np.clip(moved, [x0 + m, y0 + m], [x1 - m, y1 - m])
