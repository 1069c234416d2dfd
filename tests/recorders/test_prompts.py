"""Prompt sets: 8-9 prompts per goal in three families, spatial relations from the room spec."""

from __future__ import annotations

import numpy as np
import pytest

from recorders.prompts import WALL_NEAR, goal_prompts, reach, room_placement, room_prompt_set, sample_prompt
from recorders.sim import load_room


@pytest.mark.parametrize("room", ["room_a", "room_b"])
def test_every_goal_has_eight_or_nine_prompts_of_all_three_kinds(room):
    spec = load_room(room)
    prompts = room_prompt_set(spec)
    assert set(prompts["goals"]) == set(spec.goal_names)
    for goal, entry in prompts["goals"].items():
        kinds = [p["kind"] for p in entry["prompts"]]
        assert 8 <= len(kinds) <= 9
        assert {"plain", "attribute", "spatial"} == set(kinds)
        texts = [p["text"] for p in entry["prompts"]]
        assert len(set(texts)) == len(texts), f"{goal}: duplicate prompts {texts}"
        obj = spec.object(goal)
        category = obj.category.replace("_", " ")
        assert all(category in t for t in texts)
        attribute = [p["text"] for p in entry["prompts"] if p["kind"] == "attribute"]
        assert all(f"{obj.color} {category}" in t for t in attribute)


def test_room_a_prompts_name_colour_and_neighbours():
    texts = [p.text for p in goal_prompts(load_room("room_a"), "red_chair")]
    assert "Navigate to the chair" in texts
    assert "Go to the red chair" in texts
    assert any(t.startswith("Go to the chair next to the ") for t in texts)


def test_room_b_has_its_own_prompt_set():
    a, b = room_prompt_set(load_room("room_a")), room_prompt_set(load_room("room_b"))
    assert a["room"] == "room_a" and b["room"] == "room_b"
    assert set(a["goals"]).isdisjoint(b["goals"])


def test_room_placement_is_relative_to_the_walls():
    bounds = (-3.0, -2.0, 3.0, 2.0)
    assert room_placement((-2.7, 1.7), bounds) == "in the corner of the room"
    assert room_placement((0.0, -1.7), bounds) == "by the wall"
    assert room_placement((2.7, 0.0), bounds) == "by the wall"
    assert room_placement((0.0, 0.0), bounds) == "in the middle of the room"
    assert room_placement((3.0 - WALL_NEAR - 0.01, 0.0), bounds) == "in the middle of the room"
    assert room_placement((3.0 - WALL_NEAR - 0.49, 0.0), bounds, radius=0.5) == "by the wall"  # its footprint is


def test_room_a_bed_is_against_the_walls():
    spec = load_room("room_a")
    bed = spec.object("white_bed")
    assert reach(bed) >= 1.0  # a 2 m x 1.6 m bed
    assert "Find the white bed in the corner of the room" in [p.text for p in goal_prompts(spec, "white_bed")]


@pytest.mark.parametrize("room", ["room_a", "room_b", "procedural:3"])
def test_spatial_prompts_hold_from_any_viewpoint(room):
    # Issue 8: with random starts there is no shared viewpoint; no prompt may depend on one.
    spec = load_room(room)
    prompts = room_prompt_set(spec)
    assert prompts["version"] == 2 and "viewpoint" not in prompts
    viewer_words = ("left of", "right of", "in front of", "behind")
    for goal, entry in prompts["goals"].items():
        spatial = [p["text"] for p in entry["prompts"] if p["kind"] == "spatial"]
        assert spatial and not any(w in t for t in spatial for w in viewer_words), spatial
        obj = spec.object(goal)
        assert any(t.endswith(room_placement(obj.pos, spec.bounds, reach(obj))) for t in spatial)
    moved = spec.__class__(**{**spec.__dict__, "start": (spec.start[0] + 1.0, spec.start[1] - 0.5)})
    assert room_prompt_set(moved)["goals"] == prompts["goals"]  # a different start, the same prompts


def test_sample_prompt_is_seeded_and_from_the_goal():
    prompts = room_prompt_set(load_room("room_a"))
    texts = {p["text"] for p in prompts["goals"]["yellow_lamp"]["prompts"]}
    draws = [sample_prompt(prompts, "yellow_lamp", np.random.default_rng(s)) for s in range(40)]
    assert set(draws) <= texts and len(set(draws)) > 3
    assert draws == [sample_prompt(prompts, "yellow_lamp", np.random.default_rng(s)) for s in range(40)]
    with pytest.raises(KeyError, match="no prompts for goal 'sofa'"):
        sample_prompt(prompts, "sofa", np.random.default_rng(0))
