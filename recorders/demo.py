"""``lcla-demo``: the main job on the embedded defaults, small enough for a 2-core CPU.

1. record: the shipped Room A expert drives ``num_frames`` frames into a LeRobot v3.0 dataset,
2. augment: four augmented views per frame (a second dataset),
3. browse: one episode with its views, the top-down map and the latent series into a Rerun ``.rrd``,
4. maps: top-down PNGs of Room A (with the recorded paths) and Room B.

Everything goes under ``--output_dir`` (default ``outputs/demo``); a rerun replaces the demo's own
outputs there and touches nothing else.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

DATASET, AUGMENTED, RECORDING = "room_a_expert", "room_a_expert_aug", "room_a_episode0.rrd"


@dataclass
class DemoConfig:
    output_dir: Path = Path("outputs/demo")  # everything the demo writes goes here
    num_frames: int = 3000  # frames to record (the `demo` preset of lcla-record)
    image_size: tuple[int, int] = (224, 224)  # (height, width) of the egocentric camera
    seed: int = 0
    browse_episodes: list[int] = field(default_factory=lambda: [0])  # episodes written to the .rrd
    progress: bool = True


def _size_mb(path: Path) -> float:
    if path.is_file():
        return path.stat().st_size / 1e6
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) / 1e6


def recorded_paths(root: Path):
    """Per-episode (T, 2) robot paths, goal positions and outcomes from a recorded dataset."""
    import numpy as np
    import pyarrow.parquet as pq

    from lcla_data import schema

    table = pq.read_table(sorted((root / "data").rglob("*.parquet")),
                          columns=["episode_index", schema.ROBOT_POSE, schema.GOAL_POSITION, schema.EPISODE_OUTCOME])
    episode = table.column("episode_index").to_numpy()
    pose = np.stack(table.column(schema.ROBOT_POSE).to_numpy(zero_copy_only=False))
    goal = np.stack(table.column(schema.GOAL_POSITION).to_numpy(zero_copy_only=False))
    outcome = table.column(schema.EPISODE_OUTCOME).to_numpy()
    paths, goals, outcomes = [], [], []
    for ep in np.unique(episode):
        rows = episode == ep
        paths.append(pose[rows, :2])
        goals.append(goal[rows][0])
        outcomes.append(int(np.asarray(outcome[rows][0]).reshape(-1)[0]))
    return paths, goals, outcomes


def main(argv: list[str] | None = None) -> None:
    import draccus

    cfg = draccus.parse(config_class=DemoConfig, args=argv)
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    for name in (DATASET, AUGMENTED, f"{DATASET}.partial", RECORDING):
        target = out / name
        if target.is_dir():
            shutil.rmtree(target)
        elif target.exists():
            target.unlink()

    from lcla_data import schema
    from lcla_data.augment import augment_dataset
    from lcla_data.browse import browse
    from recorders.record import RecordConfig, record_dataset
    from recorders.sim import make_env
    from recorders.sim.topdown import save_top_down

    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    print(f"[demo 1/4] recording {cfg.num_frames} frames with the shipped Room A expert")
    dataset = record_dataset(RecordConfig(
        root=out / DATASET, repo_id="lcla/demo_room_a_expert", preset="demo", num_frames=cfg.num_frames,
        seed=cfg.seed, image_size=tuple(cfg.image_size), progress=cfg.progress,
    ))
    timings["record"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    print(f"[demo 2/4] augmenting: {schema.NUM_AUGMENTED_VIEWS} views per frame")
    augmented = augment_dataset(dataset, out / AUGMENTED, seed=cfg.seed, progress=cfg.progress)
    timings["augment"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    print(f"[demo 3/4] browsing episodes {cfg.browse_episodes} into {out / RECORDING}")
    recording = browse(augmented, episodes=cfg.browse_episodes, save=out / RECORDING)
    timings["browse"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    paths, goals, outcomes = recorded_paths(dataset)
    env_a = make_env("room_a")
    map_a = save_top_down(out / "room_a_top_down.png", env_a.spec_room, env_a.map, paths, goals,
                          env_a.config.success_distance)
    env_b = make_env("room_b")
    map_b = save_top_down(out / "room_b_top_down.png", env_b.spec_room, env_b.map)
    timings["maps"] = time.perf_counter() - t0

    frames = sum(len(p) for p in paths)
    counts = {name: outcomes.count(i) for i, name in enumerate(schema.OUTCOMES)}
    summary = {
        "frames": frames,
        "episodes": len(paths),
        "outcomes": counts,
        "dataset": str(dataset), "dataset_mb": round(_size_mb(dataset), 2),
        "augmented": str(augmented), "augmented_mb": round(_size_mb(augmented), 2),
        "recording": str(recording), "recording_mb": round(_size_mb(Path(recording)), 2),
        "maps": [str(map_a), str(map_b)],
        "seconds": {k: round(v, 1) for k, v in timings.items()},
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(f"recorded {frames} frames in {len(paths)} episodes ({counts}) -> {dataset} ({summary['dataset_mb']} MB)")
    print(f"augmented dataset -> {augmented} ({summary['augmented_mb']} MB)")
    print(f"Rerun recording -> {recording} ({summary['recording_mb']} MB); open it with: rerun {recording}")
    print(f"top-down maps -> {map_a}, {map_b}")
    print("stage times (s): " + ", ".join(f"{k} {v:.1f}" for k, v in timings.items()))


if __name__ == "__main__":
    main()
