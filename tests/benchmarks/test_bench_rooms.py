"""Procedural rooms benchmark: build time of a fresh room (spec -> compiled model + occupancy + k-means +
geodesic graph), cold and cached, and env resets/s on a fresh procedural room (random starts) next to
the fixed-room reset, all in the same run.

Targets: drawing and validating a procedural spec costs at most Room A's cold build; the procedural room
builds cold in at most 1.5x Room A's cold build; a cached build costs at most 0.25x the cold one; resets with random
starts on a fresh procedural room run at >= 0.1x the fixed-start Room A rate (each random start pays
exact-geodesic queries; the first reset per goal also its distance field).
"""

import statistics
import time

import mujoco

from recorders.sim import EnvConfig, geodesic, load_room, make_env, occupancy, procedural
from recorders.sim.geodesic import visibility_graph
from recorders.sim.mjcf import build_room_xml
from recorders.sim.occupancy import static_map

SEEDS = (1000, 1001, 1002)  # seeds no test uses: never in the on-disk cache before this run


def _clear_memory():
    occupancy._MEMORY.clear()
    geodesic._MEMORY.clear()
    procedural.procedural_room.cache_clear()


def _build(spec):
    cfg = EnvConfig()
    t0 = time.perf_counter()
    model = mujoco.MjModel.from_xml_string(build_room_xml(spec, cfg))
    static_map(spec, cfg, model)
    visibility_graph(spec, model, cfg.robot_radius, cfg.obstacle_height)
    return time.perf_counter() - t0


def _resets_per_second(env, n: int) -> float:
    t0 = time.perf_counter()
    for i in range(n):
        env.reset(seed=i)
    return n / (time.perf_counter() - t0)


def test_procedural_room_build_and_reset(bench, tmp_path, monkeypatch):
    monkeypatch.setenv("LCLA_CACHE_DIR", str(tmp_path / "generate"))
    generate = []
    specs = []
    for seed in SEEDS:  # drawing the layout and validating it (its own geodesic graph) on the compiled model
        _clear_memory()
        t0 = time.perf_counter()
        specs.append(procedural.generate_room(seed))
        generate.append(time.perf_counter() - t0)
    monkeypatch.setenv("LCLA_CACHE_DIR", str(tmp_path / "build"))  # a cold disk cache
    _clear_memory()
    room_a_cold = _build(load_room("room_a"))
    cold = []
    for spec in specs:
        _clear_memory()
        cold.append(_build(spec))
    cached = []
    for spec in specs:  # memory cleared: the disk cache (occupancy, k-means, geodesic) answers
        _clear_memory()
        cached.append(_build(spec))

    fixed_env = make_env("room_a")
    fixed_env.reset(seed=0)
    fixed_rate = statistics.median(_resets_per_second(fixed_env, 100) for _ in range(3))
    fresh_env = make_env(f"procedural:{SEEDS[0]}", start="random")
    first_rate = _resets_per_second(fresh_env, 50)  # includes each goal's first distance field
    random_rate = statistics.median(_resets_per_second(fresh_env, 100) for _ in range(3))
    room_a_random = make_env("room_a", start="random")
    room_a_random.reset(seed=0)
    room_a_random_rate = statistics.median(_resets_per_second(room_a_random, 100) for _ in range(3))

    bench.row(
        "procedural spec: generate + validate",
        statistics.median(generate),
        "s",
        baseline=room_a_cold,
        baseline_name="Room A cold build",
        max_ratio=1.0,
    )
    bench.row(
        "procedural room build, cold",
        statistics.median(cold),
        "s",
        baseline=room_a_cold,
        baseline_name="Room A cold",
        max_ratio=1.5,
    )
    bench.row(
        "procedural room build, cached",
        statistics.median(cached),
        "s",
        baseline=statistics.median(cold),
        baseline_name="procedural cold",
        max_ratio=0.25,
    )
    bench.row(
        "resets/s, fresh procedural room, random start (first 50)",
        first_rate,
        "resets/s",
        baseline=fixed_rate,
        baseline_name="Room A fixed start",
    )
    bench.row(
        "resets/s, procedural room, random start",
        random_rate,
        "resets/s",
        baseline=fixed_rate,
        baseline_name="Room A fixed start",
        min_ratio=0.1,
    )
    bench.row(
        "resets/s, Room A, random start",
        room_a_random_rate,
        "resets/s",
        baseline=fixed_rate,
        baseline_name="Room A fixed start",
        min_ratio=0.1,
    )
    bench.note(
        f"procedural seeds {SEEDS}: generate {[round(t, 2) for t in generate]} s, cold builds "
        f"{[round(t, 2) for t in cold]} s, cached {[round(t, 3) for t in cached]} s"
    )
    bench.note("build = spec -> compiled MjModel + occupancy grid + k-means clusters + geodesic visibility graph")
    bench.finish()
