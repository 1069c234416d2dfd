"""What ``lcla-train`` feeds a policy: the episode split, the frames (decoded, or their non-video columns when the
backbone's features come from the embedding cache: ``CachedFrames``, ``Features``, ``build_caches``), the epoch
order a resumed run replays (``epoch_order``), each batch through the policy's preprocessor (``prepare_batch``)
and the held-out validation (``validate``)."""

from __future__ import annotations

import logging
from typing import Any

from lcla_data import schema
from lcla_data.dataset import read_info
from models.train_config import TrainConfig, TrainError

logger = logging.getLogger(__name__)


def check_views(cfg: TrainConfig, train_views: list[str], info: dict[str, Any]) -> None:
    """Refuse a dataset holding just one of several ``train_views`` (a raw recording: ``lcla-augment`` adds
    the others) unless ``cfg.allow_single_view``; the paper trains on the frame and four augmented views."""
    present = [k for k in train_views if k in info["features"]]
    if len(train_views) < 2 or len(present) != 1:  # none present: open_dataset names the missing camera
        return
    if not cfg.allow_single_view:
        raise TrainError(
            f"{cfg.dataset.root}: 1 of the {len(train_views)} policy.train_views ({present[0]}), no "
            f"augmented camera views; expected an augmented dataset: run lcla-augment "
            f"--src={cfg.dataset.root} first, or pass --allow_single_view=true"
        )
    logger.warning(
        "%s has no augmented camera views: training on %s alone (--allow_single_view=true)",
        cfg.dataset.root,
        present[0],
    )


def split_episodes(total: int, val_fraction: float, seed: int) -> tuple[list[int], list[int]]:
    """(train, validation) episode indices; validation is at least one episode, training at least one."""
    import numpy as np

    if total < 2:
        raise TrainError(f"dataset.root: {total} episode(s); training needs at least 2 (one held out for validation)")
    if not 0.0 < val_fraction < 1.0:
        raise TrainError(f"dataset.val_fraction: expected a value in (0, 1), found {val_fraction}")
    order = np.random.default_rng(seed).permutation(total)
    num_val = min(total - 1, max(1, round(val_fraction * total)))
    return sorted(int(e) for e in order[num_val:]), sorted(int(e) for e in order[:num_val])


class CachedFrames:
    """A map-style dataset of a LeRobotDataset's non-video columns, for training on cached features."""

    def __init__(self, dataset: Any, keys: list[str]):
        self.columns = dataset.hf_dataset.select_columns(["index", "task_index", *keys]).with_format("torch")
        self.tasks = {
            int(i): str(t) for t, i in zip(dataset.meta.tasks.index, dataset.meta.tasks["task_index"], strict=True)
        }

    def __len__(self) -> int:
        return len(self.columns)

    def __getitem__(self, i: int) -> dict[str, Any]:
        item = dict(self.columns[i])
        item["task"] = self.tasks[int(item["task_index"])]
        return item


class Features:
    """Adds the cached features of each view to a preprocessed batch (``models.policies.common.views`` keys)."""

    def __init__(self, caches: dict[str, Any]):
        self.caches = caches

    def __call__(self, batch: dict[str, Any], index: Any) -> dict[str, Any]:
        from models.policies.common.views import TEXT_KEY, TEXT_POOLED_KEY, patches_key, pooled_key  # lazy: lerobot

        for key, cache in self.caches.items():
            batch[patches_key(key)], batch[pooled_key(key)] = cache.image_features(index)
        if self.caches:
            batch[TEXT_KEY], batch[TEXT_POOLED_KEY] = next(iter(self.caches.values())).text_features(batch["task"])
        return batch


def build_caches(cfg: TrainConfig, policy: Any, views: list[str]) -> dict[str, Any]:
    """One embedding cache per cached view (``plan_caches``: all views, the camera view only, or none, logged in one
    line with what it needs and what is free); the views without one are encoded on the fly every step."""
    from models.embeddings.cache import EmbeddingCache  # lazy: numpy
    from models.embeddings.plan import default_directory, plan_caches  # lazy: numpy

    backbone = policy.backbone
    if not cfg.cache or cfg.cache_views == "on_the_fly":
        logger.info(
            "embedding cache off (%s): the backbone encodes every view of every batch (on_the_fly)",
            "--cache=false" if not cfg.cache else "--cache_views=on_the_fly",
        )
        return {}
    directories = {
        key: cfg.cache_dir / key / backbone.fingerprint()[:16]
        if cfg.cache_dir is not None
        else default_directory(cfg.dataset.root, key, backbone)
        for key in views
    }
    frames = int(read_info(cfg.dataset.root)["total_frames"])
    plan = plan_caches(frames, views, policy.config.camera, backbone, directories, cfg.cache_views)
    logger.info("%s", plan.summary)
    caches = {}
    for key in plan.cached:
        prefix = None if cfg.cache_prefix_dir is None else cfg.cache_prefix_dir / key / backbone.fingerprint()[:16]
        cache = EmbeddingCache.build_or_open(
            cfg.dataset.root, key, backbone, directory=directories[key], progress=cfg.progress, prefix=prefix
        )
        if not cache.cached:  # the disk filled up meanwhile: the build said so
            logger.warning("embedding cache of %s could not be built: every view on the fly (on_the_fly)", key)
            return {}
        caches[key] = cache
    return caches


def make_loader(dataset: Any, cfg: TrainConfig, order: list[int] | None = None) -> Any:
    """A DataLoader over ``dataset`` in ``order`` (indices; None: dataset order)."""
    import torch

    if cfg.num_workers > 0:  # torchcodec decoders opened in this process must not be inherited (DESIGN.md)
        from lerobot.datasets import video_utils

        getattr(video_utils, "_default_decoder_cache", {}).clear()
    return torch.utils.data.DataLoader(
        dataset, batch_size=cfg.batch_size, sampler=order, drop_last=False, num_workers=cfg.num_workers
    )


def epoch_order(size: int, seed: int, epoch: int) -> list[int]:
    """The frames' order in ``epoch``: a permutation seeded by (seed, epoch) alone, so a resumed run replays it."""
    import numpy as np

    return np.random.default_rng([seed, epoch]).permutation(size).tolist()


def prepare_batch(raw: dict[str, Any], preprocessor: Any, features: Features, keep: list[str]) -> dict[str, Any]:
    """lerobot's preprocessor, then the recorded targets it drops (``expert.latent_*``) and cached features."""
    batch = preprocessor(dict(raw))
    device = next((v.device for v in batch.values() if hasattr(v, "device")), None)
    for key in keep:
        if key in raw:
            batch[key] = raw[key].to(device)
    return features(batch, raw.get("index"))


def validate(policy: Any, loader: Any, preprocessor: Any, features: Features, keep: list[str]) -> dict[str, float]:
    """Means over the held-out frames (the camera view only): the policy's loss; latent MSE and cosine and
    the action MSE through the frozen head (LCLAA, PELA) or the action MSE (LCBC)."""
    import torch
    import torch.nn.functional as F

    camera = policy.config.camera
    sums: dict[str, float] = {}
    count = 0
    was_training = policy.training
    policy.eval()
    with torch.no_grad():
        for raw in loader:
            batch = policy.with_targets(prepare_batch(raw, preprocessor, features, keep))
            outputs = policy.predict(policy.batch_features(batch, camera))
            n = batch[schema.ACTION].shape[0]
            targets = {k: batch[k] for k in policy.target_keys()}
            loss, _ = policy.compute_loss(outputs, targets, torch.arange(n, device=batch[schema.ACTION].device))
            metrics = {"loss": float(loss)}
            if "z_hat" in outputs:
                z_hat, z = outputs["z_hat"], batch[policy.config.latent_key]
                metrics["latent_mse"] = float(F.mse_loss(z_hat, z))
                metrics["latent_cosine"] = float(F.cosine_similarity(z_hat, z, dim=-1).mean())
            metrics["action_mse"] = float(F.mse_loss(policy.action_from_outputs(outputs), batch[schema.ACTION]))
            for k, v in metrics.items():
                sums[k] = sums.get(k, 0.0) + v * n
            count += n
    policy.train(was_training)
    return {k: v / max(count, 1) for k, v in sums.items()}
