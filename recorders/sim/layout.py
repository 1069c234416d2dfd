"""The room's geometry for a dataset's meta (``meta/lcla_room.json``): everything ``lcla-browse`` draws
on the top-down map, from the env's room spec and static map."""

from __future__ import annotations

from typing import Any

import numpy as np

from lcla_data import schema

from .env import ObjectNavEnv
from .spec_geometry import footprints, safe_goal


def room_layout(env: ObjectNavEnv) -> dict[str, Any]:
    """Everything ``lcla-browse`` draws on the top-down map, from the env's room spec."""
    spec, cfg = env.spec_room, env.config
    goals = []
    for index, obj in enumerate(spec.objects):
        variants = [safe_goal(np.asarray(t, float), spec, cfg).round(4).tolist() for t in obj.targets]
        goals.append({"index": index, "name": obj.name, "label": obj.label, "positions": variants})
    return {
        "room": spec.name,
        "source_digest": spec.digest,
        "bounds": list(spec.bounds),
        "start": list(spec.start),
        "walls": [{"from": list(w.start), "to": list(w.end), "thickness": w.thickness} for w in spec.walls],
        "objects": [
            {"name": o.name, "label": o.label, "rgba": list(o.rgba), "pos": list(o.pos), "footprint": footprints(o)}
            for o in spec.objects
        ],
        "clutter": [
            {
                "name": o.name,
                "label": o.name.replace("_", " "),
                "rgba": list(o.rgba),
                "pos": list(o.pos),
                "footprint": footprints(o),
            }
            for o in spec.clutter
        ],
        "obstacle_clusters": np.asarray(env.map.clusters).round(4).tolist(),
        "goals": goals,
        "success_distance": cfg.success_distance,
        "fps": schema.FPS,
    }
