"""Prompt templates: the language side of every recorded episode.

Each goal object gets nine prompts, in the three families of the paper's prompt figure:

* ``plain``: the category only ("Navigate to the chair");
* ``attribute``: the category and its colour ("Go to the red chair");
* ``spatial``: a relation to another object of the room or to the room itself, computed from the room spec
  ("Go to the chair next to the table", "Navigate to the lamp near the shelf", "Find the red bed in the
  corner of the room").

Every spatial relation holds from any viewpoint (issue 8: with random starts no pose is shared by all
episodes, and "left of the X as seen from the fixed start" is wrong from most of them): "next to" names the
nearest other object of a different noun, "near" the next nearest, and the placement is relative to the
room's walls ("in the corner of the room": its footprint within ``WALL_NEAR`` of two walls, "by the wall": of
one, "in the middle of the room": of none). So the set stays a pure function of the room spec, one fixed set per room,
written into every dataset's meta (``lcla_data.schema.PROMPTS_META``); version 1 (directional relations from
the start pose) is gone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from recorders.sim.room_spec import RoomObject, RoomSpec

PROMPT_SET_VERSION = 2  # 2: viewpoint-independent spatial relations (issue 8)
PROMPTS_PER_GOAL = 9

PLAIN_TEMPLATES = ("Navigate to the {category}", "Go to the {category}", "Find the {category}")
ATTRIBUTE_TEMPLATES = (
    "Go to the {color} {category}",
    "Navigate to the {color} {category}",
    "Find the {color} {category} in the room",
)
# (template, which reference: 0 = nearest, 1 = next nearest; None: relative to the room)
SPATIAL_TEMPLATES = (
    ("Go to the {category} next to the {ref}", 0),
    ("Navigate to the {category} near the {ref}", 1),
    ("Find the {color} {category} {placement}", None),
)
WALL_NEAR = 0.4  # m between an object's footprint and a bounding wall that count as "by" it


@dataclass(frozen=True)
class Prompt:
    text: str
    kind: str  # "plain" | "attribute" | "spatial"


def _noun(obj: RoomObject) -> str:
    """What a prompt calls an object: targets by category, clutter by its name ("coffee table")."""
    return (obj.category if obj.category != "clutter" else obj.name).replace("_", " ")


def reach(obj: RoomObject) -> float:
    """The object's horizontal half-extent: the farthest its parts reach from its centre (m, a bound)."""

    def part(p) -> float:
        half = max(p.size[0], p.size[1]) if p.type == "box" else p.size[0]
        return math.hypot(p.pos[0], p.pos[1]) + half

    return max((part(p) for p in obj.parts), default=0.0)


def room_placement(xy: tuple[float, float], bounds: tuple[float, float, float, float], radius: float = 0.0) -> str:
    """Where an object of footprint ``radius`` at ``xy`` sits in the room, the same from every viewpoint: "in the
    corner of the room" (within ``WALL_NEAR`` of two walls), "by the wall" (of one) or "in the middle of the
    room"."""
    x, y = xy
    x0, y0, x1, y1 = bounds
    near_x = min(x - x0, x1 - x) - radius <= WALL_NEAR
    near_y = min(y - y0, y1 - y) - radius <= WALL_NEAR
    if near_x and near_y:
        return "in the corner of the room"
    return "by the wall" if near_x or near_y else "in the middle of the room"


def goal_prompts(spec: RoomSpec, goal: str) -> list[Prompt]:
    """The nine prompts of one goal, in a fixed order (plain, attribute, spatial)."""
    obj = spec.object(goal)
    category, color = _noun(obj), obj.color
    prompts = [Prompt(t.format(category=category), "plain") for t in PLAIN_TEMPLATES]
    prompts += [Prompt(t.format(color=color, category=category), "attribute") for t in ATTRIBUTE_TEMPLATES]
    # References: other objects (targets and clutter) whose noun differs from the goal's, nearest first.
    others = [o for o in spec.objects + spec.clutter if o.name != goal and _noun(o) != category]
    others.sort(key=lambda o: (math.dist(o.pos, obj.pos), o.name))
    seen: list[RoomObject] = []
    for o in others:  # distinct nouns, so "the chair" never refers to two different references
        if all(_noun(o) != _noun(s) for s in seen):
            seen.append(o)
    placement = room_placement(obj.pos, spec.bounds, reach(obj))
    for template, rank in SPATIAL_TEMPLATES:
        if rank is not None and not seen:
            continue  # a room with nothing else in it: the room-relative prompt only
        ref = _noun(seen[min(rank, len(seen) - 1)]) if rank is not None else ""
        prompts.append(Prompt(template.format(category=category, color=color, ref=ref, placement=placement), "spatial"))
    return prompts


def room_prompt_set(spec: RoomSpec) -> dict:
    """The room's full prompt set, JSON-ready: what ``meta/lcla_prompts.json`` holds."""
    return {
        "version": PROMPT_SET_VERSION,
        "room": spec.name,
        "relations": "viewpoint-independent",  # the same for every start pose (no "viewpoint" since version 2)
        "goals": {
            goal: {
                "label": spec.object(goal).label,
                "prompts": [{"text": p.text, "kind": p.kind} for p in goal_prompts(spec, goal)],
            }
            for goal in spec.goal_names
        },
    }


def sample_prompt(prompt_set: dict, goal: str, rng: np.random.Generator) -> str:
    """One prompt of ``goal``, uniformly over its templates."""
    try:
        prompts = prompt_set["goals"][goal]["prompts"]
    except KeyError as exc:
        raise KeyError(f"prompt set of room {prompt_set.get('room')!r}: no prompts for goal {goal!r}") from exc
    return prompts[int(rng.integers(len(prompts)))]["text"]
