"""``lcla-demo``: the main job on the embedded defaults, small enough for a 2-core CPU.

1. record: the shipped default expert drives ``num_frames`` frames of Room A into a LeRobot v3.0 dataset,
2. augment: four augmented views per frame (a second dataset),
3. browse: one episode with its views, the top-down map and the latent series into a Rerun ``.rrd``,
4. maps: top-down PNGs of Room A (with the recorded paths) and Room B.

Everything goes under ``--output_dir`` (default ``outputs/demo``); a rerun replaces the demo's own
outputs there and touches nothing else.
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from recorders.sim.config import EnvConfig

logger = logging.getLogger(__name__)

DATASET, AUGMENTED, RECORDING = "room_a_expert", "room_a_expert_aug", "room_a_episode0.rrd"


@dataclass
class DemoConfig:
    """``lcla-demo`` settings. Most often changed: ``output_dir``, ``num_frames``, ``env.image_size``."""

    output_dir: Path = Path("outputs/demo")  # everything the demo writes goes here
    num_frames: int = 3000  # frames to record (the `demo` preset of lcla-record)
    env: EnvConfig = field(default_factory=lambda: EnvConfig(start="random"))  # the recording's world (random starts)
    seed: int = 0  # base env seed of the recording and seed of the augmented views
    browse_episodes: list[int] = field(default_factory=lambda: [0])  # episodes written to the .rrd
    progress: bool = True  # progress bars


def _size_mb(path: Path) -> float:
    if path.is_file():
        return path.stat().st_size / 1e6
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) / 1e6


def recorded_paths(root: Path):
    """Per-episode (T, 2) robot paths, goal positions and outcomes from a recorded dataset."""
    import numpy as np

    from lcla_data import schema
    from lcla_data.dataset import read_frames

    data = read_frames(root, ["episode_index", schema.ROBOT_POSE, schema.GOAL_POSITION, schema.EPISODE_OUTCOME])
    episode, pose, goal = data["episode_index"], data[schema.ROBOT_POSE], data[schema.GOAL_POSITION]
    outcome = data[schema.EPISODE_OUTCOME].reshape(len(episode), -1)[:, 0]
    paths, goals, outcomes = [], [], []
    for ep in np.unique(episode):
        rows = episode == ep
        paths.append(pose[rows, :2])
        goals.append(goal[rows][0])
        outcomes.append(int(outcome[rows][0]))
    return paths, goals, outcomes


def run_demo(cfg: DemoConfig) -> dict:
    """Record, augment, browse and draw the maps under ``cfg.output_dir``; returns the summary."""
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    for name in (DATASET, AUGMENTED, f"{DATASET}.partial", RECORDING):
        target = out / name
        if target.is_dir():
            shutil.rmtree(target)
        elif target.exists():
            target.unlink()

    from lcla_data import schema
    from lcla_data.augment import AugmentConfig, augment_dataset
    from lcla_data.browse import BrowseConfig, browse
    from recorders.expert.spec import DEFAULT_CHECKPOINT
    from recorders.record import RecordConfig, record_dataset
    from recorders.sim import make_env
    from recorders.sim.topdown import save_top_down

    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    logger.info("[1/4] recording %d frames with the shipped default expert (%s)", cfg.num_frames,
                DEFAULT_CHECKPOINT.name)
    dataset = record_dataset(RecordConfig(
        root=out / DATASET, repo_id="lcla/demo_room_a_expert", preset="demo", num_frames=cfg.num_frames,
        seed=cfg.seed, env=replace(cfg.env, image_size=tuple(cfg.env.image_size)), progress=cfg.progress,
    ))
    timings["record"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    logger.info("[2/4] augmenting: %d views per frame", schema.NUM_AUGMENTED_VIEWS)
    augmented = augment_dataset(AugmentConfig(src=dataset, dst=out / AUGMENTED, seed=cfg.seed, progress=cfg.progress))
    timings["augment"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    logger.info("[3/4] browsing episodes %s into %s", cfg.browse_episodes, out / RECORDING)
    recording = browse(BrowseConfig(root=augmented, episodes=list(cfg.browse_episodes), save=out / RECORDING))
    timings["browse"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    logger.info("[4/4] top-down maps")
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
    logger.info("recorded %d frames in %d episodes (%s) -> %s (%s MB)", frames, len(paths), counts, dataset,
                summary["dataset_mb"])
    logger.info("augmented dataset -> %s (%s MB)", augmented, summary["augmented_mb"])
    logger.info("Rerun recording -> %s (%s MB); open it with: rerun %s", recording, summary["recording_mb"], recording)
    logger.info("top-down maps -> %s, %s", map_a, map_b)
    logger.info("stage times (s): %s", ", ".join(f"{k} {v:.1f}" for k, v in timings.items()))
    return summary


def main(argv: list[str] | None = None) -> None:
    from lcla_data.cli import run_cli

    run_cli("demo", DemoConfig, run_demo, argv)


if __name__ == "__main__":
    main()
