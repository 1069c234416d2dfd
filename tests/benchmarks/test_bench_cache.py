"""Embedding cache benchmark: build images/s, training samples/s from the cache vs on the fly, peak memory.

Issue 9 ("Embedding cache"): training from the cache must reach >= 5x the samples/s of computing the
backbone's features on the fly, with the same adapter-like head. The cache build is compared with the
backbone alone on frames already in memory (the build adds decoding and writing). A tiny recording
(64x64 frames) and a small SigLIP-architecture backbone sized like the planned lcla-tiny (width 192,
6 layers per tower, 64 patches: DESIGN.md) stand in for the real thing; medians of interleaved repeats.
"""

from __future__ import annotations

import os
import resource
import statistics
import threading
import time

import numpy as np
import pytest
import torch

from lcla_data import schema
from lcla_data.dataset import open_dataset, read_tasks
from models.backbones import load_backbone, save_tiny_backbone
from models.embeddings.cache import EmbeddingCache

REPEATS = 3
BATCH = 32
NUM_FRAMES = 240  # twelve 20-frame episodes
CAMERA = schema.image_key()
LATENT = schema.latent_key(schema.DEFAULT_LATENT_DIM)


@pytest.fixture(scope="module")
def recording(record_tiny, tmp_path_factory):
    return record_tiny(tmp_path_factory.mktemp("bench-cache") / "data", num_frames=NUM_FRAMES)


class AdapterHead(torch.nn.Module):
    """Adapter-sized head: the text state attends over the patch tokens, then an MLP predicts the latent."""

    def __init__(self, image_dim: int, text_dim: int, embed_dim: int, width: int = 128, latent_dim: int = 256):
        super().__init__()
        self.query, self.keys = torch.nn.Linear(text_dim, width), torch.nn.Linear(image_dim, width)
        self.attention = torch.nn.MultiheadAttention(width, 4, batch_first=True)
        self.mlp = torch.nn.Sequential(
            torch.nn.Linear(width + embed_dim, 256), torch.nn.GELU(), torch.nn.Linear(256, latent_dim)
        )

    def forward(self, patches, text, pooled):
        keys = self.keys(patches)
        attended, _ = self.attention(self.query(text).unsqueeze(1), keys, keys)
        return self.mlp(torch.cat([attended.squeeze(1), pooled], dim=-1))


class PeakRss:
    """Peak resident memory of this process while the block runs (sampled every 5 ms), in MB above its start."""

    def __enter__(self):
        self.start = self.peak = self._rss()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, self._rss())

    @property
    def megabytes(self) -> float:
        return (self.peak - self.start) / 1e6

    def _sample(self):
        while not self._stop.wait(0.005):
            self.peak = max(self.peak, self._rss())

    @staticmethod
    def _rss() -> int:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def _paired_rates(run, items: int, baseline, baseline_items: int) -> tuple[float, float]:
    """Median items/s of ``run`` and of ``baseline``, repeats interleaved so both see the same machine load."""
    rates: tuple[list[float], list[float]] = ([], [])
    for repeat in range(REPEATS):
        for rate, fn, n in ((rates[0], run, items), (rates[1], baseline, baseline_items)):
            t0 = time.perf_counter()
            fn(repeat)
            rate.append(n / (time.perf_counter() - t0))
    return statistics.median(rates[0]), statistics.median(rates[1])


def test_embedding_cache_throughput(recording, tmp_path, bench):
    torch.manual_seed(0)
    torch.set_num_threads(1)  # the shared 2-core machines; the build's decoder thread takes the other core
    backbone = load_backbone(
        save_tiny_backbone(
            tmp_path / "backbone", "siglip", image_size=64, patch_size=8, hidden_size=192, num_layers=6, num_heads=6
        )
    )
    dataset = open_dataset(recording)
    total = dataset.meta.total_frames

    # --- build: decode + encode + write, against the backbone alone on frames already decoded
    frames = torch.stack([dataset[i][CAMERA] for i in range(total)])
    frames_uint8 = (frames * 255).round().to(torch.uint8)

    def backbone_only(_):
        for start in range(0, total, BATCH):
            backbone.encode_images(frames_uint8[start : start + BATCH])

    caches = []

    def build(repeat):
        # the dataset is open already, as in lcla-train (opening it is a fixed cost of seconds, not per frame)
        caches.append(
            EmbeddingCache.build_or_open(
                dataset, CAMERA, backbone, directory=tmp_path / f"c{repeat}", batch_size=BATCH, progress=False
            )
        )

    backbone_only(0)  # warm-up
    with PeakRss() as build_memory:
        build_rate, raw_rate = _paired_rates(build, total, backbone_only, total)
    cache = caches[-1]
    cache_bytes = sum(p.stat().st_size for p in cache.directory.iterdir())

    # --- training steps: the same head and optimiser, features from the cache or from the backbone
    dims = backbone.dims
    table = dataset.hf_dataset.with_format("torch")
    tasks = read_tasks(recording)
    head = AdapterHead(dims.image_dim, dims.text_dim, dims.embed_dim)
    optimiser = torch.optim.AdamW(head.parameters(), lr=1e-3)
    order = np.random.default_rng(0).permutation(total)

    def step(patches, text, pooled, target):
        loss = torch.nn.functional.mse_loss(head(patches, text, pooled), target)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()

    def on_the_fly(batches):
        def run(_):
            for b in range(batches):
                items = [dataset[int(i)] for i in order[b * BATCH : (b + 1) * BATCH]]  # LeRobot decodes the frames
                patches, pooled = backbone.encode_images(torch.stack([it[CAMERA] for it in items]))
                text, _ = backbone.encode_text([it["task"] for it in items])
                step(patches, text, pooled, torch.stack([it[LATENT] for it in items]))

        return run

    def from_cache(batches):
        def run(_):
            for b in range(batches):
                index = torch.as_tensor(order[b * BATCH : (b + 1) * BATCH])
                rows = table[index.tolist()]  # the parquet columns only: no video decoding
                patches, pooled = cache.image_features(rows["index"])
                text, _ = cache.text_features([tasks[int(t)] for t in rows["task_index"]])
                step(patches, text, pooled, rows[LATENT])

        return run

    fly_batches, cache_batches = 3, total // BATCH
    on_the_fly(1)(0)
    from_cache(1)(0)
    with PeakRss() as fly_memory:
        on_the_fly(fly_batches)(0)
    with PeakRss() as cache_memory:
        from_cache(cache_batches)(0)
    cache_rate, fly_rate = _paired_rates(
        from_cache(cache_batches), cache_batches * BATCH, on_the_fly(fly_batches), fly_batches * BATCH
    )

    bench.row(
        "cache build",
        build_rate,
        "images/s",
        baseline=raw_rate,
        baseline_name="backbone on decoded frames",
        min_ratio=0.5,
    )
    bench.row(
        "training from cache", cache_rate, "samples/s", baseline=fly_rate, baseline_name="on the fly", min_ratio=5.0
    )
    bench.row("peak RSS above start, cache builds", build_memory.megabytes, "MB")
    bench.row("peak RSS above start, a pass of training from cache", cache_memory.megabytes, "MB")
    bench.row("peak RSS above start, a pass on the fly", fly_memory.megabytes, "MB")
    bench.row("process peak RSS", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3, "MB")
    bench.note(
        f"{total} frames of 64x64, batch {BATCH}, backbone {dims}, medians of {REPEATS} interleaved repeats, "
        f"torch threads {torch.get_num_threads()}"
    )
    bench.note(
        f"cache on disk: {cache_bytes / 1e6:.2f} MB ({cache_bytes / total / 1e3:.1f} KB a frame; SigLIP2 base "
        f"would take 196 x 768 x 2 B = 301 KB a frame)"
    )
    bench.finish()
