"""Where embedding caches live and which training views get one: ``default_directory`` (one directory per dataset,
camera view and backbone), ``view_bytes`` (what one view's cache takes) and ``plan_caches`` (``lcla-train
--cache_views``: every view cached, the policy's camera view only, or none, decided before anything is built and
said in one log line)."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from .cache_format import CacheError, default_cache_root, free_bytes, human, read_header

if TYPE_CHECKING:
    from models.backbones.base import Backbone

DISK_HEADROOM = 0.95  # use at most this fraction of the free space


def default_directory(root: str | Path, camera_key: str, backbone: Backbone) -> Path:
    """Where ``build_or_open`` keeps the cache of ``camera_key`` of the dataset at ``root`` under ``backbone``."""
    root = Path(root).resolve()
    return (
        default_cache_root()
        / f"{root.name}-{hashlib.sha256(str(root).encode()).hexdigest()[:8]}"
        / camera_key
        / f"{backbone.family}-{backbone.fingerprint()[:16]}"
    )


def view_bytes(frames: int, backbone: Backbone) -> int:
    """Bytes of one view's cache: ``frames`` x (N x D_img patch tokens + D pooled) float16."""
    dims = backbone.dims
    return int(frames) * (dims.num_patches * dims.image_dim + dims.embed_dim) * 2


CACHE_CHOICES = ("all", "camera", "on_the_fly")  # what plan_caches may choose, most cached first


@dataclass(frozen=True)
class CachePlan:
    """Which training views are read from the embedding cache and which the backbone computes every step."""

    choice: str  # "all", "camera" or "on_the_fly" (CACHE_CHOICES)
    cached: tuple[str, ...]  # views read from their cache
    on_the_fly: tuple[str, ...]  # views the backbone encodes in every training step
    needed: int  # bytes the whole cache of every view takes
    usable: int  # bytes the cache may take at its root (free space x DISK_HEADROOM, or max_bytes)
    summary: str  # the one log line


def plan_caches(
    frames: int,
    views: list[str],
    camera: str,
    backbone: Backbone,
    directories: dict[str, Path],
    cache_views: str = "auto",
    max_bytes: int | None = None,
) -> CachePlan:
    """Which of ``views`` (``camera`` is the policy's own) to cache for a dataset of ``frames`` frames.

    ``cache_views``: ``all``, ``camera``, ``on_the_fly`` or ``auto`` (the first of those that fits on disk).
    ``directories``: view -> its cache directory; a view whose cache already exists there takes no more
    space. Raises ``CacheError`` (one line: needed, free, what fits) when the asked-for choice does not fit."""
    if cache_views not in ("auto", *CACHE_CHOICES):
        raise CacheError(f"cache_views: expected auto or one of {list(CACHE_CHOICES)}, found {cache_views!r}")
    per_view = view_bytes(frames, backbone)
    root = next(iter(directories.values())).parent if directories else default_cache_root()
    usable = int(min(free_bytes(root) * DISK_HEADROOM, max_bytes if max_bytes is not None else float("inf")))

    def new_bytes(keys: list[str]) -> int:  # a cache already on disk (complete or partial) holds its full files
        return (
            sum(per_view for k in keys if read_header(directories[k]) is None) if directories else per_view * len(keys)
        )

    options = {"all": list(views), "camera": [camera] if camera in views else list(views[:1]), "on_the_fly": []}
    fits = {choice: new_bytes(keys) <= usable for choice, keys in options.items()}
    choice = next(c for c in CACHE_CHOICES if fits[c]) if cache_views == "auto" else cache_views
    cached = tuple(options[choice])
    on_the_fly = tuple(v for v in views if v not in cached)
    dims = backbone.dims
    needs = (
        f"embedding cache: {len(views)} view(s) x {frames:,} frames x ({dims.num_patches} x {dims.image_dim} + "
        f"{dims.embed_dim}) float16 = {human(per_view * len(views))} ({human(per_view)} per view, "
        f"{human(new_bytes(list(views)))} not yet on disk), {human(usable)} usable at "
        f"{root if directories else default_cache_root()}"
    )
    if not fits[choice]:
        raise CacheError(
            f"cache_views={choice}: {needs}: does not fit; pass --cache_views="
            f"{next(c for c in CACHE_CHOICES if fits[c])}, or --cache_dir on a disk with room"
        )
    summary = (
        f"{needs}; cache_views={choice}"
        + (" (auto: the first that fits of all, camera, on_the_fly)" if cache_views == "auto" else "")
        + f": {len(cached)} view(s) cached"
        + (f" ({', '.join(cached)})" if cached and on_the_fly else "")
        + (f", {len(on_the_fly)} view(s) encoded by the backbone every step" if on_the_fly else "")
    )
    return CachePlan(choice, cached, on_the_fly, per_view * len(views), usable, summary)
