"""The per-frame ``lcla-augment`` that the batched one replaced (git b400411, ``lcla_data/augment.py``), kept
only as the benchmark's baseline: torchvision v2 transforms one view of one frame at a time, every
frame through LeRobot's ``add_frame`` and the original camera decoded and re-encoded. Not a library API."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from lcla_data import schema
from lcla_data.video import VideoConfig

LEROBOT_COLUMNS = ("timestamp", "frame_index", "episode_index", "index", "task_index")


def make_augmentation(image_size: tuple[int, int]):
    import torch
    from torchvision.transforms import v2

    return v2.Compose(
        [
            v2.RandomResizedCrop(image_size, scale=(0.6, 1.0), ratio=(0.85, 1.18), antialias=True),
            v2.RandomApply([v2.ColorJitter(brightness=0.4, saturation=0.4, hue=0.05)], p=0.8),
            v2.RandomApply([v2.ColorJitter(contrast=0.5)], p=0.5),
            v2.RandomAdjustSharpness(sharpness_factor=2.5, p=0.3),
            v2.RandomApply([v2.GaussianBlur(kernel_size=5, sigma=(0.1, 1.5))], p=0.3),
            v2.RandomPerspective(distortion_scale=0.25, p=0.3),
            v2.ToDtype(torch.float32, scale=True),
            v2.RandomApply([v2.GaussianNoise(mean=0.0, sigma=0.04, clip=True)], p=0.3),
            v2.RandomErasing(p=0.3, scale=(0.02, 0.12), value=0.5),
            v2.ToDtype(torch.uint8, scale=True),
        ]
    )


def augment_views_v1(frames, num_views: int, seed, transform=None):
    import torch

    n, _, h, w = frames.shape
    transform = transform or make_augmentation((h, w))
    out = torch.empty((n, num_views, 3, h, w), dtype=torch.uint8)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(np.random.SeedSequence(seed).generate_state(1)[0]))
        for i in range(n):
            for v in range(num_views):
                out[i, v] = transform(frames[i])
    return out


def augment_dataset_v1(
    src: Path,
    dst: Path,
    num_views: int = 4,
    seed: int = 0,
    camera: str = schema.DEFAULT_CAMERA,
    video: VideoConfig | None = None,
) -> Path:
    import torch
    from lerobot.datasets import LeRobotDataset
    from lerobot.datasets.video_utils import decode_video_frames

    from lcla_data.dataset import open_dataset, read_tasks
    from lcla_data.video import use_buffered_encoder

    torch.set_num_threads(1)
    key = schema.image_key(camera)
    source = open_dataset(src, require=[key])
    src_ft = source.meta.features[key]
    features = {
        k: {kk: vv for kk, vv in ft.items() if kk != "info"}
        for k, ft in source.meta.features.items()
        if k not in LEROBOT_COLUMNS
    }
    for v in range(num_views):
        features[schema.augmented_key(v, camera)] = {
            "dtype": "video",
            "shape": tuple(src_ft["shape"]),
            "names": src_ft["names"],
        }
    encoder = (video or VideoConfig()).rgb_encoder()
    out = LeRobotDataset.create(
        source.meta.repo_id + "_aug",
        fps=source.meta.fps,
        features=features,
        root=dst,
        use_videos=True,
        rgb_encoder=encoder,
    )
    use_buffered_encoder(out, encoder)
    tasks = read_tasks(src)
    columns = [k for k in features if features[k]["dtype"] not in ("video", "image")]
    table = source.hf_dataset.with_format("numpy")
    transform = make_augmentation(tuple(src_ft["shape"][:2]))
    try:
        for ep in range(source.meta.total_episodes):
            meta = source.meta.episodes[ep]
            start, stop = int(meta["dataset_from_index"]), int(meta["dataset_to_index"])
            rows = table[start:stop]
            stamps = [float(meta[f"videos/{key}/from_timestamp"]) + float(t) for t in rows["timestamp"]]
            frames = decode_video_frames(
                src / source.meta.get_video_file_path(ep, key),
                stamps,
                source.tolerance_s,
                backend="pyav",
                return_uint8=True,
            )
            views = augment_views_v1(frames, num_views, [seed, ep], transform)
            for i in range(stop - start):
                frame = {k: np.asarray(rows[k][i]).reshape(features[k]["shape"]) for k in columns}
                frame[key] = frames[i].permute(1, 2, 0).numpy()
                for v in range(num_views):
                    frame[schema.augmented_key(v, camera)] = views[i, v].permute(1, 2, 0).numpy()
                frame[schema.TASK] = tasks[int(rows["task_index"][i])]
                out.add_frame(frame)
            out.save_episode()
        out.finalize()
    except BaseException:
        out.finalize()
        shutil.rmtree(dst, ignore_errors=True)
        raise
    return dst
