"""The pretraining corpus of ``lcla-tiny``: captioned egocentric frames of procedural rooms.

Every room is ``procedural:<seed>`` (``recorders.sim.procedural``, which reads the object catalogue and
never a room spec): Room A and Room B are never in it. Per room, ``frames_per_room`` poses, most of them
on clear floor looking at a target object (+- ``yaw_noise``), the rest anywhere facing anywhere, each
with a light scale (the env's light levels, or log-uniform between the extremes), a camera height offset
and, as the env's domain randomisation does, random colours on the objects other than the one looked at.
The frame is rendered at ``render_size`` and resized (bicubic, as SigLIP's image processor) to
``image_size``; its captions come from the segmentation render (``views.RoomViewer.visible_objects``:
which objects, left / ahead / right, near / far) and the room spec (category, colour; a recoloured
object is named without a colour):

* a description of the three largest visible objects ("a red armchair on the left nearby, a brown shelf
  ahead in the distance"),
* the label of the main object ("red armchair"), a prompt of ``recorders.prompts``' plain and attribute
  templates ("Go to the red armchair"), and where it is ("the red armchair is on the left").

On disk (``root``): ``corpus.json`` (the config), and per room ``shard_<seed>.npz`` (``images``: uint8
(N, H, W, 3), written without pickle) with ``shard_<seed>.json`` (per frame: pose, recoloured objects,
visible objects, captions). The JSON is written last, so a shard with its JSON is complete: an
interrupted build resumes at the first missing shard and keeps every finished one.
"""

from __future__ import annotations

import json
import logging
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from recorders.prompts import ATTRIBUTE_TEMPLATES, PLAIN_TEMPLATES
from recorders.sim.procedural import procedural_room

from .views import Pose, RoomViewer, Visible

logger = logging.getLogger(__name__)

CORPUS_VERSION = 2
MANIFEST = "corpus.json"
EMPTY_CAPTIONS = ("an empty part of the room", "a bare wall and floor")


@dataclass
class CorpusConfig:
    """The corpus: which procedural rooms and how many frames of each. Most often changed: ``rooms``,
    ``frames_per_room``, ``root``."""

    root: Path = Path("outputs/backbone_corpus")  # directory of the shards
    first_seed: int = 10_000  # procedural:<first_seed> is the first room (expert training draws low seeds)
    rooms: int = 120  # procedural rooms, seeds first_seed .. first_seed + rooms - 1
    frames_per_room: int = 80  # frames rendered in each room
    image_size: int = 112  # px, side of the stored frames (the model's input)
    render_size: int = 224  # px, side of the render before resizing (the env's default image size)
    aimed_fraction: float = 0.9  # share of frames looking at a target object; the rest face anywhere
    distance_min: float = 0.8  # m, aimed frames: least distance to the object's centre
    distance_max: float = 4.5  # m, aimed frames: largest distance
    yaw_noise: float = 0.2  # rad, aimed frames: heading error +- this
    default_light_fraction: float = 0.4  # share of frames at the default light; the rest log-uniform
    light_min: float = 0.25  # light scale lower end (the env's very_low)
    light_max: float = 2.4  # light scale upper end (the env's very_high)
    camera_offset_max: float = 0.2  # m, camera height offset drawn from +- this (the env's -0.2 / +0.2)
    recolor_fraction: float = 0.7  # share of frames whose other objects get random colours (the env's DR)
    workers: int = 1  # processes rendering rooms in parallel


def _has_color(v: Visible, recolored: set[str]) -> bool:
    return v.name not in recolored and v.color != "plain"  # clutter without a palette is "plain"


def _noun(v: Visible, recolored: set[str]) -> str:
    return f"{v.color} {v.category}" if _has_color(v, recolored) else v.category


def _article(noun: str) -> str:
    return "an" if noun[0] in "aeiou" else "a"


def _pick_prompt(rng: np.random.Generator, noun: str, category: str, has_color: bool) -> str:
    if has_color and rng.random() < 0.6:
        color = noun[: -len(category) - 1]
        return ATTRIBUTE_TEMPLATES[int(rng.integers(len(ATTRIBUTE_TEMPLATES)))].format(color=color, category=category)
    return PLAIN_TEMPLATES[int(rng.integers(len(PLAIN_TEMPLATES)))].format(category=category)


def captions_for(
    visible: list[Visible], main: str | None, targets: set[str], recolored: set[str], rng: np.random.Generator
) -> list[str]:
    """A frame's captions from its visible objects (largest first): a description and, for the main target,
    its label, a navigation prompt and where it is. ``main``: the object looked at, if visible."""
    if not visible:
        return list(EMPTY_CAPTIONS)
    parts = []
    for v in visible[:3]:
        noun = _noun(v, recolored)
        parts.append(f"{_article(noun)} {noun} {v.where} {'nearby' if v.size == 'near' else 'in the distance'}")
    captions = [", ".join(parts)]
    by_name = {v.name: v for v in visible}
    chosen = by_name.get(main) if main is not None else None
    if chosen is None or chosen.name not in targets:
        chosen = next((v for v in visible if v.name in targets), None)
    if chosen is not None:
        noun = _noun(chosen, recolored)
        captions += [
            noun,
            _pick_prompt(rng, noun, chosen.category, _has_color(chosen, recolored)),
            f"the {noun} is {chosen.where}",
        ]
    return captions


def _draw_light(rng: np.random.Generator, cfg: CorpusConfig) -> float:
    if rng.random() < cfg.default_light_fraction:
        return 1.0
    return float(math.exp(rng.uniform(math.log(cfg.light_min), math.log(cfg.light_max))))


def render_room(seed: int, cfg: CorpusConfig) -> tuple[np.ndarray, list[dict[str, Any]]]:
    """The frames (uint8 (N, S, S, 3)) and per-frame records of ``procedural:<seed>``."""
    from PIL import Image

    spec = procedural_room(seed)
    rng = np.random.default_rng([seed, 0xC0495])
    images, records = [], []
    targets = {o.name for o in spec.objects}
    size = (cfg.render_size, cfg.render_size)
    with RoomViewer(spec, size) as viewer:
        while len(images) < cfg.frames_per_room:
            main = None
            if rng.random() < cfg.aimed_fraction:
                index = int(rng.integers(len(spec.objects)))
                main = spec.objects[index].name
                placed = viewer.aimed_pose(
                    rng, spec.objects[index], (cfg.distance_min, cfg.distance_max), cfg.yaw_noise
                )
            else:
                placed = viewer.random_pose(rng)
            if placed is None:
                continue
            offset = float(rng.uniform(-cfg.camera_offset_max, cfg.camera_offset_max)) if rng.random() < 0.5 else 0.0
            pose = Pose(*placed, camera_height_offset=offset, light_scale=_draw_light(rng, cfg))
            recolor = {}
            if rng.random() < cfg.recolor_fraction:
                recolor = {i: rng.uniform(0.1, 0.9, 3) for i, o in enumerate(viewer.objects) if o.name != main}
            viewer.pose(pose, recolor)
            rgb = viewer.render()
            visible = viewer.visible_objects(viewer.segmentation())
            recolored = {viewer.objects[i].name for i in recolor}
            image = Image.fromarray(rgb).resize((cfg.image_size, cfg.image_size), Image.Resampling.BICUBIC)
            images.append(np.asarray(image, dtype=np.uint8))
            records.append(
                {
                    "room": f"procedural:{seed}",
                    "pose": asdict(pose),
                    "main": main,
                    "recolored": sorted(recolored & {v.name for v in visible}),
                    "visible": [asdict(v) for v in visible],
                    "captions": captions_for(visible, main, targets, recolored, rng),
                }
            )
    return np.stack(images), records


def shard_paths(root: Path, seed: int) -> tuple[Path, Path]:
    return root / f"shard_{seed:06d}.npz", root / f"shard_{seed:06d}.json"


def _manifest(cfg: CorpusConfig) -> dict[str, Any]:
    skip = ("root", "rooms", "workers")  # a resumed corpus may add rooms or workers
    fields = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(cfg).items() if k not in skip}
    return {"version": CORPUS_VERSION, **fields}


def build_corpus(cfg: CorpusConfig) -> Path:
    """Render every missing shard of ``cfg.root`` (resumable); return ``cfg.root``."""
    from tqdm import tqdm

    root = Path(cfg.root)
    root.mkdir(parents=True, exist_ok=True)
    manifest_path = root / MANIFEST
    manifest = _manifest(cfg)
    if manifest_path.is_file():
        found = json.loads(manifest_path.read_text())
        if found != manifest:
            diff = sorted(k for k in manifest if found.get(k) != manifest[k])
            raise ValueError(
                f"{manifest_path}: corpus built with other settings ({', '.join(diff)}); expected "
                f"the same settings to resume, or another --corpus.root"
            )
    else:
        manifest_path.write_text(json.dumps(manifest, indent=1))
    seeds = [cfg.first_seed + i for i in range(cfg.rooms)]
    todo = [s for s in seeds if not shard_paths(root, s)[1].is_file()]
    logger.info(
        "corpus %s: %d of %d rooms to render (%d frames each)", root, len(todo), len(seeds), cfg.frames_per_room
    )
    if cfg.workers > 1 and len(todo) > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(cfg.workers) as pool:
            for seed in tqdm(
                pool.map(_write_shard, todo, [cfg] * len(todo)), total=len(todo), desc="corpus rooms", unit="room"
            ):
                logger.debug("corpus room %d written", seed)
    else:
        for seed in tqdm(todo, desc="corpus rooms", unit="room", disable=not todo):
            _write_shard(seed, cfg)
    return root


def _write_shard(seed: int, cfg: CorpusConfig) -> int:
    """Render room ``seed`` and write its shard (images first, then the JSON that marks it complete)."""
    images, records = render_room(seed, cfg)
    npz, meta = shard_paths(Path(cfg.root), seed)
    tmp = npz.with_suffix(".tmp.npz")
    np.savez(tmp, images=images)
    os.replace(tmp, npz)
    tmp_meta = meta.with_suffix(".tmp")
    tmp_meta.write_text(json.dumps({"room": f"procedural:{seed}", "frames": records}))
    os.replace(tmp_meta, meta)
    return seed


def load_corpus(root: Path, seeds: list[int] | None = None) -> tuple[np.ndarray, list[dict[str, Any]]]:
    """The complete shards of ``root`` (of ``seeds`` only, when given): images (N, S, S, 3) uint8 and the
    per-frame records."""
    root = Path(root)
    metas = sorted(root.glob("shard_*.json")) if seeds is None else [shard_paths(root, s)[1] for s in seeds]
    missing = [m.name for m in metas if not m.is_file()]
    if missing:
        raise ValueError(f"{root}: missing corpus shards {missing[:3]}; expected build_corpus to have written them")
    if not metas:
        raise ValueError(f"{root}: no corpus shards (shard_*.json); expected a directory written by build_corpus")
    images, records = [], []
    for meta in metas:
        npz = meta.with_suffix(".npz")
        frames = json.loads(meta.read_text())["frames"]
        with np.load(npz, allow_pickle=False) as data:
            shard = data["images"]
        if shard.dtype != np.uint8 or shard.ndim != 4 or len(shard) != len(frames):
            raise ValueError(
                f"{npz}: images {shard.dtype} {shard.shape}; expected uint8 (N, H, W, 3) with N = "
                f"{len(frames)} (the frames in {meta.name})"
            )
        images.append(shard)
        records.extend(frames)
    return np.concatenate(images), records


def corpus_texts(records: list[dict[str, Any]]) -> list[str]:
    """Every caption of the corpus, for the tokenizer."""
    return [c for r in records for c in r["captions"]]
