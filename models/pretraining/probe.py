"""``lcla-backbone-probe``: does a backbone tell a room's goals apart? Measured, not assumed.

For each room (Room A and Room B: evaluation only, never in the pretraining corpus) and light level, the
probe renders held-out frames where a goal is visible and central (``views.RoomViewer``: aimed poses on
clear floor, accepted when the goal covers at least ``min_fraction`` of the segmentation and its pixels'
mean column lies within ``centre_band`` of the middle; the other objects recoloured as the env's domain
randomisation does, the goal keeping its colour). Every goal label of the room is written into
``template`` ("Go to the {label}"), and each frame's projected image embedding ranks the labels' projected
text embeddings by cosine similarity (the order of SigLIP's logits). Top-1 accuracy is printed next to
chance (1 / number of labels: 1/18 in Room A, 1/12 in Room B) and next to the same architecture with
untrained weights (``baseline``), both on the same frames.
"""

from __future__ import annotations

import json
import logging
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lcla_data.cli import check_choices, run_cli

logger = logging.getLogger(__name__)


@dataclass
class ProbeConfig:
    """``lcla-backbone-probe`` settings. Most often changed: ``backbone``, ``frames_per_goal``."""

    backbone: str = "lcla-tiny"  # backbone name, Hugging Face id or save_pretrained directory
    rooms: list[str] = field(default_factory=lambda: ["room_a", "room_b"])  # rooms probed (specs or procedural:<seed>)
    # light levels (recorders.sim.config.LIGHT_LEVELS: very_low, low, default, high, very_high)
    light_levels: list[str] = field(default_factory=lambda: ["default", "very_low", "very_high"])
    frames_per_goal: int = 6  # accepted frames per goal, room and light
    template: str = "Go to the {label}"  # the text each goal label is ranked as ({label}: "red chair")
    image_size: int = 224  # px, render side (the env's default; the backbone's processor resizes)
    min_fraction: float = 0.02  # least share of the frame the goal covers
    centre_band: float = 0.12  # the goal's mean column lies within +- this of the middle (fraction of width)
    distance_min: float = 1.0  # m, from the goal's centre
    distance_max: float = 4.0  # m
    seed: int = 20_240  # pose draws (the same seed gives the same frames)
    baseline: bool = True  # also probe the untrained model with the same config
    output: Path | None = Path("outputs/probe/probe.json")  # where the table is written as JSON (None: not)


@dataclass(frozen=True)
class ProbeRow:
    room: str
    light: str
    labels: int
    frames: int
    chance: float
    top1: float
    baseline_top1: float | None


def probe_frames(room: str, light: str, cfg: ProbeConfig) -> tuple[np.ndarray, list[str], list[str]]:
    """Frames (uint8 (N, S, S, 3)) of ``room`` at ``light`` with their goal labels, and the room's labels."""
    from recorders.sim.config import LIGHT_LEVELS  # lazy: mujoco
    from recorders.sim.rooms import load_room  # lazy: mujoco

    from .views import Pose, RoomViewer  # lazy: mujoco

    spec = load_room(room)
    labels = list(dict.fromkeys(o.label for o in spec.objects))
    rng = np.random.default_rng([cfg.seed, sum(map(ord, room))])  # same poses at every light level
    frames, truth = [], []
    with RoomViewer(spec, (cfg.image_size, cfg.image_size)) as viewer:
        for goal_index, goal in enumerate(spec.objects):
            accepted, tries = 0, 0
            while accepted < cfg.frames_per_goal and tries < 60 * cfg.frames_per_goal:
                tries += 1
                placed = viewer.aimed_pose(rng, goal, (cfg.distance_min, cfg.distance_max), yaw_noise=0.1)
                if placed is None:
                    continue
                recolor = {i: rng.uniform(0.1, 0.9, 3) for i in range(len(viewer.objects)) if i != goal_index}
                viewer.pose(Pose(*placed, light_scale=LIGHT_LEVELS[light]), recolor)
                seen = {v.name: v for v in viewer.visible_objects(viewer.segmentation(), cfg.min_fraction)}
                view = seen.get(goal.name)
                if view is None or abs(view.column - 0.5) > cfg.centre_band:
                    continue
                frames.append(viewer.render())
                truth.append(goal.label)
                accepted += 1
            if accepted < cfg.frames_per_goal:
                logger.warning(
                    "%s: only %d of %d frames with %s visible and central",
                    room,
                    accepted,
                    cfg.frames_per_goal,
                    goal.name,
                )
    return np.stack(frames), truth, labels


def top1(
    backbone: Any, frames: np.ndarray, truth: list[str], labels: list[str], template: str, batch: int = 64
) -> float:
    """Share of ``frames`` whose highest-ranked label (cosine of pooled embeddings) is the true one."""
    import torch

    _, text = backbone.encode_text([template.format(label=label) for label in labels])
    text = torch.nn.functional.normalize(text.float(), dim=-1)
    hits = 0
    for start in range(0, len(frames), batch):
        _, image = backbone.encode_images(frames[start : start + batch])
        scores = torch.nn.functional.normalize(image.float(), dim=-1) @ text.T
        best = scores.argmax(dim=1).tolist()
        hits += sum(labels[b] == t for b, t in zip(best, truth[start : start + batch], strict=True))
    return hits / len(frames)


def untrained_like(backbone: Any, seed: int = 0) -> Any:
    """The same architecture, processor and tokenizer with freshly initialised weights (the probe's baseline)."""
    import torch
    from transformers import AutoModel

    from models.backbones.families import FAMILIES  # lazy: torch

    torch.manual_seed(seed)
    model = AutoModel.from_config(backbone.model.config)
    return FAMILIES[backbone.family](
        model, backbone.image_processor, backbone.tokenizer, name_or_path=f"untrained:{backbone.name_or_path}"
    )


def probe(cfg: ProbeConfig) -> list[ProbeRow]:
    """Top-1 label accuracy of ``cfg.backbone`` (and its untrained twin) per room and light level."""
    import torch

    from models.backbones.loading import load_backbone  # lazy: torch
    from recorders.sim.config import LIGHT_LEVELS  # lazy: mujoco

    check_choices(cfg)
    unknown = [level for level in cfg.light_levels if level not in LIGHT_LEVELS]
    if unknown:
        raise ValueError(f"light_levels: expected levels from {list(LIGHT_LEVELS)}, found {unknown}")
    if "{label}" not in cfg.template:
        raise ValueError(f"template: expected a text with '{{label}}', found {cfg.template!r}")
    torch.set_num_threads(min(2, torch.get_num_threads()))
    backbone = load_backbone(cfg.backbone)
    baseline = untrained_like(backbone) if cfg.baseline else None
    rows = []
    for room in cfg.rooms:
        for light in cfg.light_levels:
            frames, truth, labels = probe_frames(room, light, cfg)
            row = ProbeRow(
                room,
                light,
                len(labels),
                len(frames),
                1.0 / len(labels),
                top1(backbone, frames, truth, labels, cfg.template),
                top1(baseline, frames, truth, labels, cfg.template) if baseline is not None else None,
            )
            logger.info(
                "%s %s: top-1 %.3f (chance %.3f, untrained %s) over %d frames",
                room,
                light,
                row.top1,
                row.chance,
                "-" if row.baseline_top1 is None else f"{row.baseline_top1:.3f}",
                row.frames,
            )
            rows.append(row)
    if cfg.output is not None:
        out = Path(cfg.output)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(
            json.dumps(
                {"backbone": cfg.backbone, "template": cfg.template, "rows": [asdict(r) for r in rows]}, indent=1
            )
        )
        logger.info("wrote %s", out)
    return rows


def format_table(rows: list[ProbeRow], name: str = "backbone") -> str:
    """The probe's rows as a Markdown table."""
    lines = [
        f"| room | light | labels | frames | chance | {name} top-1 | untrained top-1 |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        base = "-" if r.baseline_top1 is None else f"{r.baseline_top1:.3f}"
        lines.append(f"| {r.room} | {r.light} | {r.labels} | {r.frames} | {r.chance:.3f} | {r.top1:.3f} | {base} |")
    return "\n".join(lines)


def probe_and_print(cfg: ProbeConfig) -> list[ProbeRow]:
    """``probe`` with its table written to stdout (the command's output)."""
    import sys

    rows = probe(cfg)
    sys.stdout.write(format_table(rows, Path(cfg.backbone).name) + "\n")
    return rows


def main(argv: list[str] | None = None) -> None:
    run_cli("backbone-probe", ProbeConfig, probe_and_print, argv)


if __name__ == "__main__":
    main()
