"""Prompt templates: the language side of every recorded episode.

Each goal object gets nine prompts, in the three families of the paper's prompt figure:

* ``plain``: the category only ("Navigate to the chair");
* ``attribute``: the category and its colour ("Go to the red chair");
* ``spatial``: a relation to another object of the room, computed from the room spec
  ("Go to the chair next to the table", "Find the lamp left of the shelf").

Spatial relations are read from the fixed start pose (``RoomSpec.start``), which every episode
shares: "left of the X" means left as seen by the robot standing at the start and looking at X.
"Next to" names the nearest other object of a different category; directional relations use the
next nearest ones. The set is a pure function of the room spec, so Room A and Room B each have their
own fixed set; it is written into every dataset's meta (``lcla_data.schema.PROMPTS_META``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from recorders.sim.room_spec import RoomObject, RoomSpec

PROMPT_SET_VERSION = 1
PROMPTS_PER_GOAL = 9

PLAIN_TEMPLATES = ("Navigate to the {category}", "Go to the {category}", "Find the {category}")
ATTRIBUTE_TEMPLATES = (
    "Go to the {color} {category}",
    "Navigate to the {color} {category}",
    "Find the {color} {category} in the room",
)
# (template, which reference: 0 = nearest, 1 / 2 = next nearest, each with a relation word)
SPATIAL_TEMPLATES = (
    ("Go to the {category} next to the {ref}", 0),
    ("Navigate to the {category} {relation} the {ref}", 1),
    ("Find the {color} {category} {relation} the {ref}", 2),
)


@dataclass(frozen=True)
class Prompt:
    text: str
    kind: str  # "plain" | "attribute" | "spatial"


def _noun(obj: RoomObject) -> str:
    """What a prompt calls an object: targets by category, clutter by its name ("coffee table")."""
    return (obj.category if obj.category != "clutter" else obj.name).replace("_", " ")


def spatial_relation(goal_xy: tuple[float, float], ref_xy: tuple[float, float], viewer_xy: tuple[float, float]) -> str:
    """"left of" / "right of" / "in front of" / "behind": where the goal lies relative to the
    reference, seen from ``viewer_xy`` looking at the reference."""
    view = np.asarray(ref_xy, float) - np.asarray(viewer_xy, float)
    norm = float(np.linalg.norm(view))
    view = view / norm if norm > 1e-9 else np.array([1.0, 0.0])
    offset = np.asarray(goal_xy, float) - np.asarray(ref_xy, float)
    along = float(offset @ view)  # > 0: farther from the viewer than the reference
    left = float(view[0] * offset[1] - view[1] * offset[0])  # z of view x offset: > 0 is to the left
    if abs(left) >= abs(along):
        return "left of" if left > 0 else "right of"
    return "behind" if along > 0 else "in front of"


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
    for template, rank in SPATIAL_TEMPLATES:
        ref = seen[min(rank, len(seen) - 1)]
        relation = spatial_relation(obj.pos, ref.pos, spec.start)
        prompts.append(Prompt(template.format(category=category, color=color, ref=_noun(ref), relation=relation),
                              "spatial"))
    return prompts


def room_prompt_set(spec: RoomSpec) -> dict:
    """The room's full prompt set, JSON-ready: what ``meta/lcla_prompts.json`` holds."""
    return {
        "version": PROMPT_SET_VERSION,
        "room": spec.name,
        "viewpoint": list(spec.start),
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
