"""``lcla-demo``: the whole pipeline on the embedded defaults, small enough for 2 CPU cores (``make demo``).

1. record + augment (``record_demo``, a plain function: the shipped expert drives ``num_frames`` frames of Room A
   from random starts, four augmented views per frame, one browsed episode and the top-down maps),
2. backbone: the shipped ``lcla-tiny`` when it is on disk, else a tiny *untrained* SigLIP built with
   ``models.backbones.tiny`` (logged as such: its results show the plumbing, not the paper's numbers),
3. train LCLAA, PELA and LCBC on the augmented recording (``lcla-train``, cached embeddings),
   and, with ``--stock_policies='[act]'`` (``make demo-stock``), stock LeRobot policies on the raw recording
   (``lerobot-train``, ``models.stock_train``; off by default: ACT takes 1.2-3.4 s a step on 2 busy cores,
   so its ``stock_steps=300`` add 6-17 min to the demo's ~6.5),
4. evaluate them and the privileged expert in Room A and Room B (``lcla-eval``, the main suite) with an
   ``.rrd`` of a few episodes with LCLAA's attention, and print the main table beside the paper's,
5. write the Hugging Face cards of both datasets and the three policies (``hub_cards.write_cards``).

Each stage's time is logged and written to ``output_dir/summary.json``. ``--preset=paper`` runs the paper's
scale (52k frames, 10 epochs, 30 episodes per goal, both protocols); README.md states its expected time.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from lcla_data import schema
from lcla_data.augment import AugmentConfig, augment_dataset
from lcla_data.browse import BrowseConfig, browse
from lcla_data.cli import check_choices, run_cli
from lcla_data.dataset import read_frames
from models.eval.evaluate import LclaEvalConfig, run_eval
from models.eval.tables import main_table
from models.policy_types import POLICY_TYPES
from models.results import PRESETS, resolve_backbone, run_ablations, run_results
from models.shipped import shipped_rows
from models.stock_train import POLICY_FLAGS, train_stock
from models.train import train
from models.train_config import TrainConfig, TrainDatasetConfig
from recorders.expert.spec import DEFAULT_CHECKPOINT
from recorders.record import RecordConfig, record_dataset
from recorders.sim import make_env
from recorders.sim.config import EnvConfig
from recorders.sim.topdown import save_top_down

logger = logging.getLogger(__name__)

PresetName = Literal["demo", "paper", "results", "results-ablations"]
DATASET, AUGMENTED, RECORDING = "room_a_expert", "room_a_expert_aug", "room_a_episode0.rrd"  # under output_dir


@dataclass
class PipelineConfig:
    """``lcla-demo`` settings. Most often changed: ``output_dir``, ``preset``, ``backbone``."""

    output_dir: Path = Path("outputs/demo")  # everything the demo writes goes here (a rerun replaces it)
    # demo: minutes on 2 CPU cores; paper: the paper's scale; results / results-ablations: make results(-ablations)
    preset: PresetName = "demo"
    num_frames: int | None = None  # frames to record (None: the preset's)
    epochs: int | None = None  # training epochs per policy (None: the preset's)
    steps: int | None = None  # cap optimizer steps per policy (smoke runs)
    episodes_per_goal: int | None = None  # evaluation episodes per goal (None: the preset's)
    max_goals: int | None = None  # evaluate the first max_goals goals of each room (None: the preset's)
    protocols: list[str] | None = None  # evaluation protocols (None: the preset's)
    image_size: tuple[int, int] | None = None  # camera (height, width) (None: the preset's)
    backbone: str | None = None  # backbone id or directory (None: lcla-tiny if shipped, else a tiny untrained one)
    policies: list[str] = field(default_factory=lambda: list(POLICY_TYPES))  # policies to train and evaluate
    stock_policies: list[str] = field(default_factory=list)  # stock LeRobot baselines to train too: act, diffusion
    stock_steps: int = 300  # lerobot-train steps per stock policy (batch stock_batch_size)
    stock_batch_size: int = 8  # lerobot-train frames per step of the stock policies
    num_envs: int = 8  # evaluation envs stepping together
    rerun_episodes: int = 2  # evaluation episodes per policy and room in the .rrd
    batch_size: int = 64  # training frames per step
    device: str = "cpu"  # torch device for training and evaluation
    seed: int = 0  # recording, augmentation and training seed
    eval_seed: int = 50_000  # results preset: episode i of every goal uses env seed eval_seed + i (never recorded)
    save_every: int | None = 50  # results preset: training steps between checkpoints (a kill loses fewer)
    docs: bool = False  # results preset: also write docs/results.md and its curves (make results)
    ship: bool = False  # results preset: copy the trained policies to models/policies/checkpoints/<type>-results
    analysis: bool = True  # results preset: measure where the gap to the expert comes from (models.results_analysis)
    analysis_episodes_per_goal: int = 3  # results preset: episodes per goal, room and protocol of each analysis
    scale_fractions: list[float] = field(default_factory=lambda: [0.25, 0.5])  # results preset: LCLAA data curve
    oracle_rounds: int = 4  # results preset: on-policy rounds of the oracle (state -> z) alignment (0: none)
    expert_v1_control: bool = True  # results preset: LCLAA aligned to expert v1 (no pursuit hint) in v1's world
    progress: bool = True  # progress bars


def _size_mb(path: Path) -> float:
    if path.is_file():
        return path.stat().st_size / 1e6
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) / 1e6


def recorded_paths(root: Path) -> tuple[list[Any], list[Any], list[int]]:
    """Per-episode (T, 2) robot paths, goal positions and outcomes from a recorded dataset."""
    import numpy as np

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


def record_demo(
    out: Path,
    num_frames: int,
    env: EnvConfig,
    seed: int = 0,
    progress: bool = True,
    browse_episodes: Sequence[int] = (0,),
) -> dict[str, Any]:
    """The demo's data: the shipped default expert records ``num_frames`` frames in ``env`` (the demo uses random
    starts in Room A) into ``out/room_a_expert``, four augmented views per frame into ``out/room_a_expert_aug``,
    ``browse_episodes`` into a Rerun ``.rrd`` and top-down PNGs of Room A (with the recorded paths) and Room B.
    A rerun replaces these outputs and touches nothing else in ``out``; returns what was written, with sizes,
    outcomes and each step's seconds."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for name in (DATASET, AUGMENTED, f"{DATASET}.partial", RECORDING):
        target = out / name
        if target.is_dir():
            shutil.rmtree(target)
        elif target.exists():
            target.unlink()

    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    logger.info("[1/4] recording %d frames with the shipped default expert (%s)", num_frames, DEFAULT_CHECKPOINT.name)
    dataset = record_dataset(
        RecordConfig(
            root=out / DATASET,
            repo_id="lcla/demo_room_a_expert",
            preset="demo",
            num_frames=num_frames,
            seed=seed,
            env=replace(env, image_size=tuple(env.image_size)),
            progress=progress,
        )
    )
    timings["record"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    logger.info("[2/4] augmenting: %d views per frame", schema.NUM_AUGMENTED_VIEWS)
    augmented = augment_dataset(AugmentConfig(src=dataset, dst=out / AUGMENTED, seed=seed, progress=progress))
    timings["augment"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    logger.info("[3/4] browsing episodes %s into %s", list(browse_episodes), out / RECORDING)
    recording = browse(BrowseConfig(root=augmented, episodes=list(browse_episodes), save=out / RECORDING))
    timings["browse"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    logger.info("[4/4] top-down maps")
    paths, goals, outcomes = recorded_paths(dataset)
    env_a = make_env("room_a")
    map_a = save_top_down(
        out / "room_a_top_down.png", env_a.spec_room, env_a.map, paths, goals, env_a.config.success_distance
    )
    env_b = make_env("room_b")
    map_b = save_top_down(out / "room_b_top_down.png", env_b.spec_room, env_b.map)
    timings["maps"] = time.perf_counter() - t0

    frames = sum(len(p) for p in paths)
    counts = {name: outcomes.count(i) for i, name in enumerate(schema.OUTCOMES)}
    recorded = {
        "frames": frames,
        "episodes": len(paths),
        "outcomes": counts,
        "dataset": str(dataset),
        "dataset_mb": round(_size_mb(dataset), 2),
        "augmented": str(augmented),
        "augmented_mb": round(_size_mb(augmented), 2),
        "recording": str(recording),
        "recording_mb": round(_size_mb(Path(recording)), 2),
        "maps": [str(map_a), str(map_b)],
        "seconds": {k: round(v, 1) for k, v in timings.items()},
    }
    logger.info(
        "recorded %d frames in %d episodes (%s) -> %s (%s MB)",
        frames,
        len(paths),
        counts,
        dataset,
        recorded["dataset_mb"],
    )
    logger.info("augmented dataset -> %s (%s MB)", augmented, recorded["augmented_mb"])
    logger.info("Rerun recording -> %s (%s MB); open it with: rerun %s", recording, recorded["recording_mb"], recording)
    logger.info("top-down maps -> %s, %s", map_a, map_b)
    logger.info("stage times (s): %s", ", ".join(f"{k} {v:.1f}" for k, v in timings.items()))
    return recorded


def shipped_table(protocol: str) -> str:
    """The main table of the policies lcla ships (``models.shipped``), from their stored evaluation: what the method
    reaches at the results preset's scale, beside the demo's own tiny rows."""
    rows = shipped_rows(protocol)
    title = "**Shipped policies, make results and lcla-align-online (protocol"
    return main_table(rows, protocol).replace("**Ours (protocol", title, 1) if rows else ""


def run_pipeline(cfg: PipelineConfig) -> dict:
    """Record, augment, train and evaluate under ``cfg.output_dir``; returns the summary."""

    check_choices(cfg)

    unknown = sorted(set(cfg.stock_policies) - set(POLICY_FLAGS))
    if unknown:
        raise ValueError(f"stock_policies: expected entries of {list(POLICY_FLAGS)}, found {unknown}")
    if cfg.preset == "results":
        return run_results(cfg)
    if cfg.preset == "results-ablations":
        return run_ablations(cfg)
    p = PRESETS[cfg.preset]
    frames, epochs, episodes, max_goals, protocols, image_size = (
        p.frames,
        p.epochs,
        p.episodes_per_goal,
        p.max_goals,
        list(p.protocols),
        p.image_size,
    )
    frames, epochs = cfg.num_frames or frames, cfg.epochs or epochs
    episodes, protocols = cfg.episodes_per_goal or episodes, cfg.protocols or protocols
    image_size = tuple(cfg.image_size or image_size)
    max_goals = cfg.max_goals or max_goals
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    for name in ("train", "eval"):
        if (out / name).exists():
            shutil.rmtree(out / name)
    timings: dict[str, float] = {}
    t_all = time.perf_counter()

    logger.info("[1/4] record %d frames and augment (record_demo)", frames)
    t0 = time.perf_counter()
    env = EnvConfig(start="random", image_size=image_size)  # the demo preset's world: random starts
    recorded = record_demo(out, frames, env, seed=cfg.seed, progress=cfg.progress)
    timings.update({f"record/{k}": v for k, v in recorded["seconds"].items()})
    timings["record+augment"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    backbone, backbone_note = resolve_backbone(cfg, out)
    logger.info("[2/4] backbone: %s", backbone_note)
    timings["backbone"] = time.perf_counter() - t0

    import torch

    torch.set_num_threads(os.cpu_count() or 1)  # the in-process augmentation left torch at one thread
    checkpoints: dict[str, str] = {}
    validation: dict[str, dict] = {}
    for policy_type in cfg.policies:
        logger.info("[3/4] train %s (%d epochs over %s)", policy_type, epochs, recorded["augmented"])
        t0 = time.perf_counter()
        train_dir = out / "train" / policy_type
        train_cfg = TrainConfig(
            dataset=TrainDatasetConfig(root=Path(recorded["augmented"])),
            output_dir=train_dir,
            epochs=epochs,
            steps=cfg.steps,
            batch_size=cfg.batch_size,
            num_workers=0,
            cache_dir=out / "cache",
            seed=cfg.seed,
            progress=cfg.progress,
        )
        train_cfg.policy = replace(train_cfg.policy, type=policy_type)
        validation[policy_type] = train(train_cfg, [f"--backbone={backbone}"])
        checkpoints[policy_type] = str(train_dir / "checkpoints" / "last" / "pretrained_model")
        timings[f"train/{policy_type}"] = time.perf_counter() - t0

    stock_checkpoints: dict[str, str] = {}
    for policy_type in cfg.stock_policies:
        logger.info(
            "[3/4] train stock LeRobot %s (lerobot-train, %d steps of %d frames over %s)",
            policy_type,
            cfg.stock_steps,
            cfg.stock_batch_size,
            recorded["dataset"],
        )
        t0 = time.perf_counter()
        stock_checkpoints[policy_type] = str(
            train_stock(
                Path(recorded["dataset"]),
                out / "train" / f"stock_{policy_type}",
                policy_type,
                cfg.stock_steps,
                cfg.stock_batch_size,
                repo_id="lcla/demo_room_a_expert",
                seed=cfg.seed,
            )
        )
        timings[f"train/stock_{policy_type}"] = time.perf_counter() - t0
        logger.info("stock %s trained in %.1f s", policy_type, timings[f"train/stock_{policy_type}"])

    evaluated = ", ".join([*cfg.policies, *(f"stock {p}" for p in cfg.stock_policies)])
    logger.info(
        "[4/4] evaluate expert + %s in Room A and Room B (%d episode(s) per goal, %s goals per room, protocols %s)",
        evaluated,
        episodes,
        max_goals or "all",
        protocols,
    )
    t0 = time.perf_counter()
    eval_cfg = LclaEvalConfig(
        policies=["expert", *checkpoints.values(), *stock_checkpoints.values()],
        episodes_per_goal=episodes,
        max_goals=max_goals,
        protocols=list(protocols),
        num_envs=cfg.num_envs,
        env=EnvConfig(domain_randomization=False, image_size=image_size),
        output_dir=out / "eval",
        rerun=cfg.rerun_episodes > 0,
        rerun_episodes=cfg.rerun_episodes,
        progress=cfg.progress,
    )
    eval_cfg.policy.device = cfg.device
    results = run_eval(eval_cfg)
    timings["eval"] = time.perf_counter() - t0

    shipped = shipped_table(protocols[0])
    if shipped:
        logger.info("the shipped policies at scale (make results, docs/results.md; fresh seeds):\n%s", shipped)

    from hub_cards import write_cards  # lazy: upward (UPWARD_EXCEPTIONS)

    t0 = time.perf_counter()
    cards = write_cards(
        datasets=[recorded["dataset"], recorded["augmented"]],
        policies=list(checkpoints.values()),
        eval_json=out / "eval" / "main" / "results.json",
    )
    logger.info("cards: %s", ", ".join(str(c) for c in cards))
    timings["cards"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_all

    summary = {
        "preset": cfg.preset,
        "frames": recorded["frames"],
        "episodes_recorded": recorded["episodes"],
        "epochs": epochs,
        "episodes_per_goal": episodes,
        "max_goals": max_goals,
        "protocols": list(protocols),
        "image_size": list(image_size),
        "backbone": backbone,
        "backbone_note": backbone_note,
        "dataset": recorded["dataset"],
        "augmented": recorded["augmented"],
        "checkpoints": checkpoints,
        "stock_checkpoints": stock_checkpoints,
        "stock_steps": cfg.stock_steps if stock_checkpoints else 0,
        "validation": validation,
        "eval_results": str(out / "eval" / "main" / "results.json"),
        "eval_table": str(out / "eval" / "main" / "table.md"),
        "recordings": results.get("recordings", []),
        "cards": [str(c) for c in cards],
        "seconds": {k: round(v, 1) for k, v in timings.items()},
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    logger.info("main table above: %s (backbone: %s)", out / "eval" / "main" / "table.md", backbone_note)
    logger.info("stage times (s): %s", ", ".join(f"{k} {v:.1f}" for k, v in timings.items()))
    logger.info("summary -> %s; evaluation recordings -> %s", out / "summary.json", ", ".join(summary["recordings"]))
    return summary


def main(argv: list[str] | None = None) -> None:
    run_cli("demo", PipelineConfig, run_pipeline, argv)


if __name__ == "__main__":
    main()
