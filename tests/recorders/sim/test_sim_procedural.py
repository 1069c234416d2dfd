"""Procedural rooms: a seeded generator returning the loader's RoomSpec, from a catalogue that is data."""

import dataclasses
import math
import re
import sys

import mujoco
import numpy as np
import pytest

from recorders.prompts import PROMPTS_PER_GOAL, room_prompt_set
from recorders.sim import EnvConfig, RoomSpecError, load_room, make_env
from recorders.sim.catalogue import CATALOGUE_PATH, load_catalogue
from recorders.sim.env import safe_goal
from recorders.sim.geodesic import visibility_graph
from recorders.sim.mjcf import build_room_xml
from recorders.sim.procedural import RoomGenConfig, RoomGenerationError, generate_room
from recorders.sim.room_cli import main as room_main
from recorders.sim.room_writer import room_to_toml
from recorders.sim.start_pose import random_start, reachable_distance

SEEDS = range(16)


@pytest.fixture(scope="module")
def rooms():
    return {seed: generate_room(seed) for seed in SEEDS}


def test_the_same_seed_gives_the_same_room(rooms):
    again = generate_room(3)
    assert again == rooms[3] and again.digest == rooms[3].digest
    assert len({spec.digest for spec in rooms.values()}) == len(rooms)


def test_generated_rooms_respect_the_ranges_and_are_well_formed(rooms):
    gen = RoomGenConfig()
    partitions = set()
    for spec in rooms.values():
        x0, y0, x1, y1 = spec.bounds
        assert gen.width_range[0] - 0.01 <= x1 - x0 <= gen.width_range[1] + 0.01
        assert gen.depth_range[0] - 0.01 <= y1 - y0 <= gen.depth_range[1] + 0.01
        partitions.add((len(spec.walls) - 4) // 2)  # two segments per partition, around its opening
        assert gen.targets_range[0] <= len(spec.objects) <= gen.targets_range[1]
        names = [o.name for o in spec.objects + spec.clutter]
        assert len(names) == len(set(names))
        for obj in spec.objects:
            assert obj.name == f"{obj.color}_{obj.category}"
            assert all(x0 <= t[0] <= x1 and y0 <= t[1] <= y1 for t in obj.targets)
        assert {lt.directional for lt in spec.lights} == {True, False}
    assert partitions == {0, 1, 2}


@pytest.mark.parametrize("seed", [0, 5])
def test_an_env_on_a_procedural_room_reaches_every_goal(seed, rooms):
    env = make_env(f"procedural:{seed}")
    assert env.spec_room == rooms[seed] and env.map.clusters.shape == (50, 2)
    for goal in env.spec_room.goal_names:
        _, info = env.reset(seed=0, options={"goal": goal})
        assert math.isfinite(info["shortest_path_length"]), goal
        _, info = env.reset(seed=1, options={"goal": goal, "start": "random"})
        assert info["shortest_path_length"] >= env.config.start_min_goal_distance
    obs, *_ = env.step(np.zeros(2, np.float32))
    assert obs.shape == (159,) and env.render().shape == (224, 224, 3)


@pytest.mark.slow
@pytest.mark.parametrize("first", range(0, 200, 10))
def test_every_goal_of_200_procedural_rooms_gets_a_random_start_the_robot_can_drive_in_time(first):
    # Ten rooms per case (about 3 s of CPU, mostly generating them): the env's sampler on each room's geodesic
    # graph, no stepping. Without the cap 54 of these 2374 starts lie farther than 7.8 m (up to 9.3 m in Room A).
    cfg = EnvConfig(start="random")
    longest = 0.8 * reachable_distance(cfg)  # 0.8 x 0.65 m/s x 15 s = 7.8 m
    lengths = []
    for seed in range(first, first + 10):
        spec = load_room(f"procedural:{seed}")
        graph = visibility_graph(
            spec, mujoco.MjModel.from_xml_string(build_room_xml(spec, cfg)), cfg.robot_radius, cfg.obstacle_height
        )
        rng = np.random.default_rng(seed)
        for goal in spec.goal_names:  # a room without such a start raises StartPoseError
            start = random_start(rng, spec, goal, graph, cfg, lambda t, spec=spec: safe_goal(t, spec, cfg))
            lengths.append((start.shortest_path_length, spec.source, goal))
    assert len(lengths) >= 10 * 8  # 8 to 16 goals per room
    assert [x for x in lengths if not cfg.start_min_goal_distance <= x[0] <= longest] == []


def test_a_generated_room_round_trips_through_toml(tmp_path, rooms):
    spec = rooms[7]
    path = tmp_path / "room.toml"
    path.write_text(room_to_toml(spec))
    loaded = load_room(path)
    assert dataclasses.replace(loaded, source=spec.source) == spec
    assert loaded.digest == spec.digest  # the same fingerprint: the same cached occupancy, clusters, geodesics


GENERATE_AND_LIST_OPENED_FILES = """
import json, sys
opened = []
sys.addaudithook(lambda event, args: opened.append(str(args[0])) if event == "open" else None)
from recorders.sim.procedural import generate_room
del opened[:]  # imports done: from here on only what generating a room opens
generate_room(101)
print(json.dumps([path for path in opened if path.endswith(".toml")]))
"""


def test_room_b_is_never_opened_by_the_generator():
    import json
    import subprocess
    from pathlib import Path

    # A fresh interpreter with an audit hook on every file open (no memoised room, no leaked hook).
    repo = Path(__file__).resolve().parents[3]
    out = subprocess.run(
        [sys.executable, "-c", GENERATE_AND_LIST_OPENED_FILES], capture_output=True, text=True, cwd=repo, timeout=300
    )
    assert out.returncode == 0, out.stderr[-2000:]
    opened = json.loads(out.stdout.strip().splitlines()[-1])
    assert any(path.endswith("catalogue.toml") for path in opened)  # the hook does see the generator's reads
    assert not [path for path in opened if path.endswith(("room_a.toml", "room_b.toml"))], opened


def test_room_b_categories_are_in_the_catalogue_with_their_own_shapes_and_colours(rooms):
    catalogue = load_catalogue()
    room_b = load_room("room_b")
    by_name = {c.name: c for c in catalogue.categories}
    assert len(catalogue.categories) >= 30
    for obj in room_b.objects:
        category = by_name[obj.category]
        assert obj.color not in category.colors, obj.name
        assert all(template != obj.parts for template in category.templates), obj.name
    labels_b = {o.name for o in room_b.objects}
    assert not labels_b & {o.name for spec in rooms.values() for o in spec.objects}


def test_rooms_have_distinct_cache_fingerprints(tmp_path, monkeypatch, rooms):
    from recorders.sim import EnvConfig, geodesic, occupancy
    from recorders.sim.pursuit import clearance_levels

    monkeypatch.setenv("LCLA_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(occupancy, "_MEMORY", {})
    monkeypatch.setattr(geodesic, "_MEMORY", {})
    make_env("procedural:0")
    make_env("procedural:5")
    files = sorted(p.name for p in (tmp_path / "static_maps").glob("procedural_*.npz"))
    # Per room: occupancy + k-means, and a geodesic graph per inflation: the robot radius (SPL's L) and the path
    # hint's clearances (recorders/sim/pursuit.py).
    graphs = 1 + len(clearance_levels(EnvConfig().path_clearance))
    assert [f.split("-")[0] for f in files] == ["procedural_0"] * (1 + graphs) + ["procedural_5"] * (1 + graphs)
    assert sum("geodesic" in f for f in files) == 2 * graphs


def test_prompts_work_on_a_procedural_room(rooms):
    prompts = room_prompt_set(rooms[2])
    assert set(prompts["goals"]) == set(rooms[2].goal_names)
    assert all(len(g["prompts"]) == PROMPTS_PER_GOAL for g in prompts["goals"].values())


CATALOGUE_EDITS = [
    (
        "size = [0.95, 0.38, 0.21]",
        "size = [0.95, -0.38, 0.21]",
        r"categories\[0\]\.templates\[0\]\[0\]\.size\[1\]",
        "positive",
    ),
    (
        'colors = ["green", "grey", "blue", "brown", "beige", "red"]',
        'colors = ["green", "mauve"]',
        r"categories\[0\]\.colors\[1\]",
        "unknown colour 'mauve'",
    ),
    ('placement = "wall"', 'placement = "ceiling"', r"categories\[0\]\.placement", "expected one of"),
    (
        'type = "box", size = [0.95, 0.38, 0.21]',
        'type = "cone", size = [0.95, 0.38, 0.21]',
        r"categories\[0\]\.templates\[0\]\[0\]\.type",
        "expected one of",
    ),
    (
        "red = [0.82, 0.14, 0.12]",
        "red = [1.82, 0.14, 0.12]",
        r"colors\.red",
        "expected colour components in [0, 1], found [1.82",
    ),
    ('name = "armchair"', 'name = "sofa"', r"categories\[1\]\.name", "duplicate name 'sofa'"),
]


@pytest.mark.parametrize("old, new, field, message", CATALOGUE_EDITS)
def test_catalogue_errors_name_the_file_and_field(tmp_path, old, new, field, message):
    text = CATALOGUE_PATH.read_text()
    assert old in text
    path = tmp_path / "catalogue.toml"
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(RoomSpecError) as err:
        load_catalogue(path)
    assert str(path) in str(err.value) and re.search(field, str(err.value)) and message in str(err.value), err.value


def test_impossible_ranges_fail_with_the_reason():
    with pytest.raises(RoomGenerationError, match=r"procedural:4: no valid room in 3 attempts \(too few targets"):
        generate_room(4, RoomGenConfig(targets_range=(60, 60), max_attempts=3))


def test_bad_procedural_seed_is_a_spec_error():
    with pytest.raises(RoomSpecError, match=r"expected 'procedural:<seed>' .* found 'abc'"):
        load_room("procedural:abc")


def test_lcla_room_writes_a_loadable_spec_and_its_png(tmp_path):
    room_main(["--seed=9", f"--output={tmp_path}"])
    spec = load_room(tmp_path / "procedural_9.toml")
    assert dataclasses.replace(spec, source="procedural:9") == generate_room(9)
    assert spec.digest == generate_room(9).digest
    from PIL import Image

    assert Image.open(tmp_path / "procedural_9_top_down.png").size[0] > 300
    with pytest.raises(SystemExit, match=r"^lcla-room: error: procedural:9: no valid room"):
        room_main(
            ["--seed=9", f"--output={tmp_path}", "--generator.targets_range=[60, 60]", "--generator.max_attempts=2"]
        )


def test_lcla_room_names_the_seed_flag_for_a_negative_seed_and_writes_nothing(tmp_path):
    with pytest.raises(SystemExit, match=r"^lcla-room: error: seed: found -1; expected a non-negative integer"):
        room_main(["--seed", "-1", f"--output={tmp_path / 'rooms'}"])
    assert not (tmp_path / "rooms").exists()


def test_a_procedural_room_env_passes_the_gymnasium_checker():
    from gymnasium.utils.env_checker import check_env

    check_env(make_env("procedural:2", start="random"), skip_render_check=True)


def test_recording_on_a_procedural_room_with_random_starts(tmp_path, record_tiny, rooms):
    import json

    from lcla_data import schema

    # A 20-frame episode (0.67 s) cannot reach any goal 2 m away: the test lifts the cap on the start's distance
    env = EnvConfig(
        room="procedural:2",
        start="random",
        image_size=(64, 64),
        episode_seconds=20 / schema.FPS,
        start_max_path_fraction=None,
    )
    root = record_tiny(tmp_path / "procedural", env=env, num_frames=20)  # one episode
    room = json.loads((root / schema.ROOM_META).read_text())
    prompts = json.loads((root / schema.PROMPTS_META).read_text())
    assert room["room"] == "procedural_2" and room["source_digest"] == rooms[2].digest
    assert set(prompts["goals"]) == set(rooms[2].goal_names)


def test_a_room_with_an_unreachable_target_is_redrawn_and_then_rejected():
    # A 0.2 m opening is closed to the 0.24 m robot: targets far behind the partition (their 1.5 m success
    # disc does not reach across it) fail validation.
    closed = RoomGenConfig(
        width_range=(10.5, 11.0), min_zone_width=4.5, partitions_range=(1, 1), opening_range=(0.2, 0.2), max_attempts=3
    )
    with pytest.raises(
        RoomGenerationError,
        match=r"procedural:6: no valid room in 3 attempts \(.*unreachable from "
        r"the start",
    ):
        generate_room(6, closed)
