"""``lcla-augment``: four augmented views of every recorded frame, written as a new LeRobot dataset.

Layout decision: the augmented dataset has the same episodes, frames, indices and features as its
source plus one extra camera per view, ``observation.images.<camera>_aug0`` .. ``_aug3`` (videos).
So frame ``i`` of the output holds the original image and its four views side by side, any LeRobot
loader reads it unchanged, and a trainer that wants "52k steps -> 260k samples" draws the camera key
per sample (``lcla_data.schema.augmented_key``). The original camera is decoded and re-encoded with
the same codec settings as the views.

The views follow the paper ("random combinations of cropping, colour jitter, contrast and sharpness
changes, blurring, perspective distortion, noise injection, and random erasing") with torchvision's v2
transforms; each is applied with its own probability, so every view is a different random
combination. Randomness is seeded per (seed, episode): the output does not depend on how many
episodes are processed or in which order.

Usage::

    lcla-augment --src outputs/datasets/room_a_demo --dst outputs/datasets/room_a_demo_aug
"""

from __future__ import annotations

import logging
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import schema
from .video import VideoConfig

logger = logging.getLogger(__name__)

LEROBOT_COLUMNS = ("timestamp", "frame_index", "episode_index", "index", "task_index")


@dataclass
class AugmentConfig:
    """``lcla-augment`` settings. Most often changed: ``src``, ``dst``, ``seed``."""

    src: Path = Path("outputs/datasets/room_a_expert")  # a dataset written by lcla-record
    dst: Path | None = None  # the augmented dataset (must not exist); None: <src>_aug
    num_views: int = schema.NUM_AUGMENTED_VIEWS  # augmented views per frame (paper: four)
    seed: int = 0  # views are seeded per (seed, episode)
    camera: str = schema.DEFAULT_CAMERA  # the camera to augment
    episodes: list[int] | None = None  # a subset of episodes, renumbered from 0 (None: all)
    video: VideoConfig = field(default_factory=VideoConfig)  # encoding of the camera and its views
    progress: bool = True  # progress bar in views/s


def make_augmentation(image_size: tuple[int, int]):
    """The per-view transform: uint8 (3, H, W) -> uint8 (3, H, W), torchvision v2."""
    import torch
    from torchvision.transforms import v2

    return v2.Compose([
        v2.RandomResizedCrop(image_size, scale=(0.6, 1.0), ratio=(0.85, 1.18), antialias=True),  # cropping
        v2.RandomApply([v2.ColorJitter(brightness=0.4, saturation=0.4, hue=0.05)], p=0.8),  # colour jitter
        v2.RandomApply([v2.ColorJitter(contrast=0.5)], p=0.5),  # contrast
        v2.RandomAdjustSharpness(sharpness_factor=2.5, p=0.3),  # sharpness
        v2.RandomApply([v2.GaussianBlur(kernel_size=5, sigma=(0.1, 1.5))], p=0.3),  # blurring
        v2.RandomPerspective(distortion_scale=0.25, p=0.3),  # perspective distortion
        v2.ToDtype(torch.float32, scale=True),
        v2.RandomApply([v2.GaussianNoise(mean=0.0, sigma=0.04, clip=True)], p=0.3),  # noise injection
        v2.RandomErasing(p=0.3, scale=(0.02, 0.12), value=0.5),  # random erasing
        v2.ToDtype(torch.uint8, scale=True),
    ])


def augment_views(frames, num_views: int, seed: int | list[int], transform=None):
    """``frames`` uint8 (N, 3, H, W) tensor -> uint8 (N, num_views, 3, H, W), reproducible for ``seed``."""
    import numpy as np
    import torch

    n, _, h, w = frames.shape
    transform = transform or make_augmentation((h, w))
    out = torch.empty((n, num_views, 3, h, w), dtype=torch.uint8)
    torch_seed = int(np.random.SeedSequence(seed).generate_state(1)[0])
    with torch.random.fork_rng(devices=[]):  # v2 draws from the global generator; keep the caller's intact
        torch.manual_seed(torch_seed)
        for i in range(n):
            for v in range(num_views):
                out[i, v] = transform(frames[i])
    return out


def augmented_features(features: dict[str, dict[str, Any]], camera: str, num_views: int) -> dict[str, dict]:
    src = features[schema.image_key(camera)]
    out = {k: {kk: vv for kk, vv in ft.items() if kk != "info"} for k, ft in features.items()
           if k not in LEROBOT_COLUMNS}
    for v in range(num_views):
        out[schema.augmented_key(v, camera)] = {"dtype": "video", "shape": tuple(src["shape"]), "names": src["names"]}
    return out


def augment_dataset(cfg: AugmentConfig) -> Path:
    """Write ``cfg.dst``: the episodes of ``cfg.src`` with ``cfg.num_views`` augmented camera keys. Returns it.

    ``src`` is only read; ``dst`` is assembled in ``<dst>.partial`` and renamed when complete.
    """
    import numpy as np
    import torch
    from tqdm import tqdm

    from .dataset import DatasetError, open_dataset, read_meta, read_tasks, write_meta
    from .video import use_buffered_encoder

    torch.set_num_threads(1)  # per-image kernels: extra threads only contend with the video encoders

    from .cli import check_choices

    check_choices(cfg)
    src, camera, num_views, seed = Path(cfg.src), cfg.camera, cfg.num_views, cfg.seed
    dst = Path(cfg.dst) if cfg.dst is not None else src.with_name(src.name + "_aug")
    if dst.exists():
        raise FileExistsError(f"{dst}: already exists; choose another --dst or remove it")
    key = schema.image_key(camera)
    source = open_dataset(src, require=[key])
    if source.meta.features[key]["dtype"] != "video":
        raise DatasetError(f"{src / 'meta' / 'info.json'}: feature {key!r} has dtype "
                           f"{source.meta.features[key]['dtype']!r}, expected 'video'")
    from lerobot.datasets import LeRobotDataset
    from lerobot.datasets.video_utils import decode_video_frames

    work = dst.with_name(dst.name + ".partial")
    shutil.rmtree(work, ignore_errors=True)
    features = augmented_features(source.meta.features, camera, num_views)
    encoder = cfg.video.rgb_encoder()
    out = LeRobotDataset.create(source.meta.repo_id + "_aug", fps=source.meta.fps, features=features, root=work,
                                use_videos=True, rgb_encoder=encoder)
    use_buffered_encoder(out, encoder)
    tasks = read_tasks(src)
    columns = [k for k in features if features[k]["dtype"] not in ("video", "image")]
    table = source.hf_dataset.with_format("numpy")
    image_size = tuple(source.meta.features[key]["shape"][:2])
    transform = make_augmentation(image_size)
    selected = list(cfg.episodes) if cfg.episodes is not None else list(range(source.meta.total_episodes))
    total = sum(int(source.meta.episodes[e]["length"]) for e in selected)
    bar = tqdm(total=total * num_views, unit="view", desc="augment", disable=not cfg.progress, dynamic_ncols=True)
    t0 = time.perf_counter()
    try:
        for ep in selected:
            meta = source.meta.episodes[ep]
            start, stop = int(meta["dataset_from_index"]), int(meta["dataset_to_index"])
            rows = table[start:stop]
            video = src / source.meta.get_video_file_path(ep, key)
            stamps = [float(meta[f"videos/{key}/from_timestamp"]) + float(t) for t in rows["timestamp"]]
            try:
                frames = decode_video_frames(video, stamps, source.tolerance_s, backend="pyav", return_uint8=True)
            except Exception as exc:
                raise DatasetError(f"{video}: could not decode episode {ep} ({type(exc).__name__}: {exc})") from exc
            views = augment_views(frames, num_views, [seed, ep], transform)
            for i in range(stop - start):
                frame = {k: np.asarray(rows[k][i]).reshape(features[k]["shape"]) for k in columns}
                frame[key] = frames[i].permute(1, 2, 0).numpy()
                for v in range(num_views):
                    frame[schema.augmented_key(v, camera)] = views[i, v].permute(1, 2, 0).numpy()
                frame[schema.TASK] = tasks[int(rows["task_index"][i])]
                out.add_frame(frame)
            out.save_episode()
            bar.update((stop - start) * num_views)
        out.finalize()
    except BaseException:
        out.finalize()
        shutil.rmtree(work, ignore_errors=True)
        raise
    finally:
        bar.close()
    try:
        for name in (schema.PROMPTS_META, schema.ROOM_META):
            payload = read_meta(src, name, required=False)
            if payload:
                write_meta(work, name, payload)
        write_meta(work, schema.AUGMENT_META, {
            "source": str(src), "num_views": num_views, "seed": seed, "camera": camera,
            "view_keys": [schema.augmented_key(v, camera) for v in range(num_views)],
            "episodes": selected, "transform": repr(transform), "wall_seconds": round(time.perf_counter() - t0, 2),
        })
        open_dataset(work)  # files, meta/episodes pointers (lcla_data.integrity) and LeRobot's loader
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)  # no partial output left behind
        raise
    work.rename(dst)
    return dst


def _augment_command(cfg: AugmentConfig) -> Path:
    dst = augment_dataset(cfg)
    logger.info("wrote %s", dst)
    return dst


def main(argv: list[str] | None = None) -> None:
    from .cli import run_cli

    run_cli("augment", AugmentConfig, _augment_command, argv)


if __name__ == "__main__":
    main()
