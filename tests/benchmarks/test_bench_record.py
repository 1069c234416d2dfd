"""Recording benchmark: recorded frames/s end to end (sim, render, latents, video encoding, LeRobot
writer, merge) and augmented views/s at 224x224, each next to the raw step+render limit measured in
the same run; plus the browse time and .rrd size of a 150-frame episode and the on-disk size.

Targets (issue "recording"): >= 150 recorded frames/s and >= 50% of the raw limit; browse <= 5 s and
<= 5 MB for 150 frames. Prints the numbers; asserts only that they were measured (shared machines).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

FRAMES = 1800
SIZE = (224, 224)


def _raw_step_render_rate(n: int = 300) -> float:
    from recorders.expert import FrozenExpert
    from recorders.sim import make_env

    env = make_env("room_a", image_size=SIZE, render_preset="fast")
    expert = FrozenExpert.random(seed=0)
    actions = expert.act(np.zeros((1, expert.obs_dim), np.float32)).repeat(n, 0)  # fixed: time sim only
    env.reset(seed=0)
    env.render()
    t0 = time.perf_counter()
    for i in range(n):
        _, _, terminated, truncated, _ = env.step(actions[i])
        env.render()
        if terminated or truncated:
            env.reset(seed=i)
    rate = n / (time.perf_counter() - t0)
    env.close()
    return rate


def _size_mb(root: Path) -> float:
    return sum(p.stat().st_size for p in root.rglob("*") if p.is_file()) / 1e6


def test_record_augment_browse_throughput(tmp_path):
    import lerobot.datasets  # noqa: F401  (import cost is not recording cost)
    import torch

    from lcla_data import schema
    from lcla_data.augment import augment_dataset, augment_views
    from lcla_data.browse import browse
    from recorders.record import RecordConfig, record_dataset

    torch.set_num_threads(1)
    raw = _raw_step_render_rate()

    t0 = time.perf_counter()
    root = record_dataset(RecordConfig(root=tmp_path / "bench", num_frames=FRAMES, random_expert_seed=0,
                                       keep="all", episode_steps=150, image_size=SIZE, progress=False))
    record_s = time.perf_counter() - t0
    import json

    frames = json.loads((root / "meta" / "info.json").read_text())["total_frames"]
    recorded = frames / record_s
    mb_per_1000 = _size_mb(root) / frames * 1000
    alternatives = {}
    for name, options in (("in one process (no pipeline)", {"pipeline": False}),
                          ("two shard workers, merged", {"num_workers": 2})):
        t0 = time.perf_counter()
        record_dataset(RecordConfig(root=tmp_path / name.split()[0], num_frames=FRAMES // 2, random_expert_seed=0,
                                    keep="all", episode_steps=150, image_size=SIZE, progress=False, **options))
        alternatives[name] = FRAMES // 2 / (time.perf_counter() - t0)
    raw_after = _raw_step_render_rate()

    images = torch.randint(0, 255, (40, 3, *SIZE), dtype=torch.uint8)
    t0 = time.perf_counter()
    augment_views(images, 4, 0)
    views_kernel = 160 / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    aug = augment_dataset(root, tmp_path / "bench_aug", progress=False)
    views_end_to_end = 4 * frames / (time.perf_counter() - t0)

    t0 = time.perf_counter()
    rrd = browse(aug, episodes=[0], save=tmp_path / "aug_ep0.rrd")
    browse_stored_s, browse_stored_mb = time.perf_counter() - t0, rrd.stat().st_size / 1e6
    t0 = time.perf_counter()
    rrd = browse(root, episodes=[0], save=tmp_path / "ep0.rrd")
    browse_computed_s, browse_computed_mb = time.perf_counter() - t0, rrd.stat().st_size / 1e6
    recording = json.loads((root / schema.ROOM_META).read_text())["recording"]
    ep0, steady = recording["shards"][0], frames / recording["wall_seconds"]

    raw_limit = (raw + raw_after) / 2
    print(f"\n[record] raw step+render limit (224x224, fast): {raw:.0f} / {raw_after:.0f} frames/s (before/after)")
    print(f"[record] recorded end to end: {recorded:.0f} frames/s ({frames} frames in {record_s:.1f} s) = "
          f"{recorded / raw_limit:.0%} of the raw limit; target >= 150 frames/s and >= 50%")
    print(f"[record] of which recording the shard (before merge and the final load check): {steady:.0f} frames/s = "
          f"{steady / raw_limit:.0%} of the raw limit")
    for name, rate in alternatives.items():
        print(f"[record] {name}: {rate:.0f} frames/s ({FRAMES // 2} frames incl. process start-up) = "
              f"{rate / raw_limit:.0%} of the one-process raw limit")
    print(f"[record] on disk: {mb_per_1000:.2f} MB per 1,000 frames (video + parquet + meta); shard info {ep0}")
    print(f"[augment] views/s: {views_kernel:.0f} (transforms only), {views_end_to_end:.0f} end to end "
          f"(decode, 4 views, 5-camera encode, write) = {views_end_to_end / raw_limit:.2f}x the raw frame limit")
    print(f"[browse] 150-frame episode, stored views: {browse_stored_s:.2f} s, {browse_stored_mb:.2f} MB; "
          f"computed views: {browse_computed_s:.2f} s, {browse_computed_mb:.2f} MB (target <= 5 s, <= 5 MB)")
    assert recorded > 0 and views_end_to_end > 0 and frames >= FRAMES
