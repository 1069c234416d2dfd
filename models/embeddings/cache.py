"""Embedding cache: a frozen backbone's features of a dataset's frames, computed once and memory-mapped.

A frozen backbone gives the same features for the same frame every epoch, so training reads them from
disk instead of running the vision tower again::

    from models.backbones import load_backbone
    from models.embeddings.cache import EmbeddingCache

    backbone = load_backbone("google/siglip2-base-patch16-224")
    cache = EmbeddingCache.build_or_open(dataset_root, "observation.images.ego", backbone)
    patches, pooled = cache.image_features(batch["index"], batch["observation.images.ego"])  # (B,N,D_img), (B,D)
    T, text_pooled = cache.text_features(batch["task"])                                     # (B,D_txt), (B,D)

* ``image_features(index, images)``: rows ``index`` (LeRobot's global frame ``index`` column) of the cache,
  as float tensors on the backbone's device. When the cache would not fit on disk, ``cache.cached`` is
  False and the same call runs the backbone on ``images`` (batched on-the-fly features), so a training
  loop is written once. ``cache.patches[i]`` / ``cache.pooled[i]`` are the raw fp16 memmap rows and
  ``cache.rows(index)`` gathers them as numpy arrays; sent to a DataLoader worker, a cache reopens its
  memmaps there instead of copying them.
* ``text_features(prompts)``: each distinct prompt is encoded once per backbone and kept (the dataset's
  tasks and prompt set are encoded when the cache is opened and stored next to the image features).

On disk, one directory per (dataset, camera key, backbone), by default
``$LCLA_CACHE`` (else ``~/.cache/lcla/embeddings``) ``/<dataset name>-<path hash>/<camera key>/<family>-<backbone
fingerprint>``: ``header.json`` (what the cache was built from, array shapes, frames done), ``patches.f16``
and ``pooled.f16`` (raw float16 arrays, ``numpy.memmap``; no pickle) and ``text.safetensors``.
The dataset fingerprint covers ``meta/`` and ``data/`` file contents and the video files' names and sizes;
the backbone fingerprint its config, image processor config and weights hash (files: ``cache_format.py``).

Opening checks the header against the dataset, camera and backbone asked for:

* same dataset, camera and backbone, fewer frames done than the dataset holds: the build resumes;
* the dataset at the same root has changed (stale): the cache is rebuilt;
* built for another dataset (another root and fingerprint), camera or backbone, or an array file of the
  wrong size (truncated): a one-line ``CacheError`` naming the file and what was expected; nothing on
  disk is changed.

Before building, the size is logged; where it would not fit on disk (or exceeds ``max_bytes``) that is
logged too and the returned cache computes features on the fly.

Several views (a frame and its augmented copies) at paper scale need more than a disk holds: 52k frames x 5 views x
196 patches x 768 x fp16 is about 79 GB. ``plan_caches`` decides, before anything is built, which views are cached
and which the backbone computes every step, and says it in one log line (what the cache needs, what is free):
``all`` (every view cached), ``camera`` (the policy's camera view cached, the augmented views on the fly: a fifth
of the disk) or ``on_the_fly`` (nothing cached); ``lcla-train --cache_views`` picks one or lets ``auto`` take the
first that fits.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .cache_format import (
    ARRAYS,
    HEADER,
    TEXT_FILE,
    CacheError,
    build_lock,
    check_header,
    dataset_fingerprint,
    default_cache_root,
    free_bytes,
    human,
    make_header,
    open_array,
    read_header,
    write_json,
)

if TYPE_CHECKING:
    import torch

    from models.backbones.base import Backbone

logger = logging.getLogger(__name__)

DISK_HEADROOM = 0.95  # use at most this fraction of the free space
TEXT_BATCH = 256


class EmbeddingCache:
    """Image features of one (dataset, camera key, backbone), memory-mapped fp16, and text features per prompt.

    Build or open one with ``EmbeddingCache.build_or_open``; ``cached`` is False when features are computed
    on the fly instead (the cache would not fit on disk)."""

    def __init__(self, backbone: Backbone, directory: Path | None = None, header: dict[str, Any] | None = None) -> None:
        self.backbone = backbone
        self.directory = directory
        self.header = header
        self.patches: np.memmap | None = None
        self.pooled: np.memmap | None = None
        self._text: dict[str, tuple[Any, Any]] = {}
        if header is not None and directory is not None:
            self.patches, self.pooled = (open_array(self.directory, self.header, name, "r") for name in ARRAYS)
            self._load_text()

    @property
    def cached(self) -> bool:
        return self.patches is not None

    def __len__(self) -> int:
        return 0 if self.patches is None else len(self.patches)

    # --- reading
    def image_features(self, index: Any, images: Any = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(patches (B, N, D_img), pooled (B, D)) of frames ``index`` (global frame indices), float, on the
        backbone's device; computed from ``images`` when ``cached`` is False."""
        import torch

        if not self.cached:
            if images is None:
                raise CacheError(
                    "image_features: this cache computes features on the fly (it did not fit on "
                    "disk); pass the batch's images"
                )
            return self.backbone.encode_images(images)
        patches, pooled = self.rows(torch.as_tensor(index).reshape(-1).cpu().numpy())
        device, dtype = self.backbone.device, self.backbone.dtype
        return torch.from_numpy(patches).to(device, dtype), torch.from_numpy(pooled).to(device, dtype)

    def rows(self, index: Any) -> tuple[np.ndarray, np.ndarray]:
        """The fp16 (patches, pooled) rows of frames ``index`` as numpy arrays (for DataLoader workers)."""
        if not self.cached:
            raise CacheError("rows: this cache computes features on the fly (it did not fit on disk)")
        rows = np.asarray(index, dtype=np.int64).reshape(-1)
        bad = rows[(rows < 0) | (rows >= len(self))]
        if bad.size:
            raise CacheError(
                f"{self.directory}: frame index {int(bad[0])} out of range; the cache holds frames 0..{len(self) - 1}"
            )
        order = np.argsort(rows)  # sorted reads are sequential on disk
        patches = np.empty((len(rows), *self.patches.shape[1:]), np.float16)
        pooled = np.empty((len(rows), self.pooled.shape[1]), np.float16)
        patches[order], pooled[order] = self.patches[rows[order]], self.pooled[rows[order]]
        return patches, pooled

    def __getstate__(self) -> dict[str, Any]:
        # Sent to a DataLoader worker: the memmaps are reopened there, never copied through a pipe.
        return {**self.__dict__, "patches": None, "pooled": None}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if self.header is not None and self.directory is not None:
            self.patches, self.pooled = (open_array(self.directory, self.header, name, "r") for name in ARRAYS)

    def text_features(self, prompts: list[str]) -> tuple[torch.Tensor, torch.Tensor]:
        """(T (B, D_txt), pooled (B, D)) of ``prompts``, each distinct prompt encoded once and kept."""
        import torch

        prompts = [prompts] if isinstance(prompts, str) else list(prompts)
        if not prompts:
            raise CacheError("text_features: expected at least one prompt, found an empty list")
        self._encode_prompts([p for p in dict.fromkeys(prompts) if p not in self._text])
        device = self.backbone.device
        return (
            torch.stack([self._text[p][0] for p in prompts]).to(device),
            torch.stack([self._text[p][1] for p in prompts]).to(device),
        )

    def _encode_prompts(self, prompts: list[str]) -> None:
        for start in range(0, len(prompts), TEXT_BATCH):
            chunk = prompts[start : start + TEXT_BATCH]
            text, pooled = self.backbone.encode_text(chunk)
            for i, prompt in enumerate(chunk):
                self._text[prompt] = (text[i].detach().cpu(), pooled[i].detach().cpu())

    def _ensure_text(self, root: Path) -> None:
        """Encode the dataset's tasks and prompt set once and store them with the cache."""
        missing = [p for p in dataset_prompts(root) if p not in self._text]
        if missing:
            self._encode_prompts(missing)
            self._save_text()

    def _save_text(self) -> None:
        import torch
        from safetensors.torch import save_file

        prompts = sorted(self._text)
        tensors = {
            "T": torch.stack([self._text[p][0] for p in prompts]).contiguous(),
            "pooled": torch.stack([self._text[p][1] for p in prompts]).contiguous(),
        }
        tmp = self.directory / (TEXT_FILE + ".tmp")
        save_file(
            tensors,
            str(tmp),
            metadata={
                "prompts": json.dumps(prompts),
                "backbone": self.header["backbone"]["fingerprint"],
                "text_preprocessing": self._text_preprocessing(),
            },
        )
        os.replace(tmp, self.directory / TEXT_FILE)

    def _load_text(self) -> None:
        from safetensors import safe_open

        path = self.directory / TEXT_FILE
        if not path.is_file():
            return
        try:
            with safe_open(str(path), framework="pt") as f:
                meta = f.metadata() or {}
                prompts = json.loads(meta.get("prompts", "[]"))
                text, pooled = f.get_tensor("T"), f.get_tensor("pooled")
        except Exception as exc:  # safetensors raises several types for truncated or foreign files
            raise CacheError(
                f"{path}: not a readable text-feature file ({type(exc).__name__}: {exc}); "
                f"expected the safetensors file this cache wrote"
            ) from exc
        if meta.get("backbone") != self.header["backbone"]["fingerprint"] or len(prompts) != len(text):
            raise CacheError(
                f"{path}: built for another backbone or inconsistent ({len(prompts)} prompts, "
                f"{len(text)} rows); expected backbone {self.header['backbone']['fingerprint'][:12]}"
            )
        if meta.get("text_preprocessing") != self._text_preprocessing():  # tokenized otherwise: encoded again
            logger.info(
                "%s: text features made with other text preprocessing (%s, now %s); encoding the prompts again",
                path,
                meta.get("text_preprocessing"),
                self._text_preprocessing(),
            )
            return
        self._text.update({p: (text[i], pooled[i]) for i, p in enumerate(prompts)})

    def _text_preprocessing(self) -> str:
        """The backbone's text preprocessing (lower-casing, padding) as stored beside the text features."""
        text = getattr(self.backbone, "text", None)
        return json.dumps(text.as_dict() if text is not None else None, sort_keys=True)

    # --- files
    # --- building
    @classmethod
    def build_or_open(
        cls,
        dataset: str | Path | Any,
        camera_key: str,
        backbone: Backbone,
        directory: str | Path | None = None,
        batch_size: int = 32,
        max_bytes: int | None = None,
        progress: bool = True,
        prefix: str | Path | None = None,
    ) -> EmbeddingCache:
        """The cache of ``camera_key``'s frames of ``dataset`` (a root, or a ``LeRobotDataset`` already open on all
        its episodes) under ``backbone``.

        Opens a complete cache, resumes a partial one, rebuilds a stale one, or builds it (``batch_size``
        frames per backbone call). ``directory``: where the cache lives (default under
        ``default_cache_root()``). ``max_bytes``: the most disk it may take; beyond it (or the free space)
        the returned cache computes features on the fly. ``prefix``: the directory of a complete cache (same
        camera and backbone) of a dataset whose episodes are this one's first episodes (an aggregate that
        appended episodes to it, as an on-policy round does): a new build copies its rows, checks them against
        the backbone on the first and last copied frames, and encodes only the frames after them."""
        from lcla_data.dataset import DatasetError, read_info, require_features

        if not isinstance(batch_size, int) or batch_size < 1:
            raise CacheError(f"batch_size: expected a positive integer, found {batch_size!r}")
        if max_bytes is not None and max_bytes < 0:
            raise CacheError(f"max_bytes: expected a non-negative number of bytes or None, found {max_bytes!r}")
        if isinstance(dataset, str | os.PathLike):
            root, opened = Path(dataset).resolve(), None
        else:  # reused only when open on every episode: the build reads frames by global index
            root, opened = Path(dataset.root).resolve(), dataset if dataset.episodes is None else None
        info = read_info(root)
        require_features(root, info, [camera_key])
        if info["features"][camera_key]["dtype"] != "video":
            raise DatasetError(
                f"{root / 'meta' / 'info.json'}: feature {camera_key!r} has dtype "
                f"{info['features'][camera_key]['dtype']!r}, expected 'video'"
            )
        directory = Path(directory) if directory is not None else default_directory(root, camera_key, backbone)
        with build_lock(directory):  # several processes (accelerate ranks) asking at once: one builds
            return cls._build_or_open(
                root,
                opened,
                camera_key,
                backbone,
                directory,
                info,
                batch_size,
                max_bytes,
                progress,
                None if prefix is None else Path(prefix),
            )

    @classmethod
    def _build_or_open(
        cls,
        root: Path,
        opened: Any,
        camera_key: str,
        backbone: Any,
        directory: Path,
        info: dict[str, Any],
        batch_size: int,
        max_bytes: int | None,
        progress: bool,
        prefix: Path | None = None,
    ) -> EmbeddingCache:
        from lcla_data.dataset import open_dataset

        wanted = make_header(root, dataset_fingerprint(root), int(info["total_frames"]), camera_key, backbone)
        existing = read_header(directory)
        if existing is not None and check_header(directory, existing, wanted) == "stale":
            logger.warning(
                "%s: stale embedding cache (the dataset at %s changed since it was built); rebuilding", directory, root
            )
            existing = None
        if existing is not None:
            cache = cls(backbone, directory, existing)  # checks the array files' sizes
            if existing["frames_done"] >= existing["dataset"]["total_frames"]:
                logger.info("%s: embedding cache of %d frames opened", directory, existing["frames_done"])
                cache._ensure_text(root)
                return cache
            logger.info(
                "%s: resuming the embedding cache at frame %d of %d",
                directory,
                existing["frames_done"],
                existing["dataset"]["total_frames"],
            )
            header = existing
        else:
            header = wanted
        size = sum(int(np.prod(a["shape"])) * 2 for a in header["arrays"].values())
        limit = min(free_bytes(directory) * DISK_HEADROOM, max_bytes if max_bytes is not None else float("inf"))
        needed = size if existing is None else 0  # a partial cache already holds its full-size files
        frames, num_patches, image_dim = header["arrays"]["patches"]["shape"]
        logger.info(
            "embedding cache for %s [%s] under %s: %d frames x (%d x %d + %d) float16 = %s at %s",
            root,
            camera_key,
            backbone.name_or_path,
            frames,
            num_patches,
            image_dim,
            header["arrays"]["pooled"]["shape"][1],
            human(size),
            directory,
        )
        if needed > limit:
            logger.warning(
                "embedding cache would take %s but only %s may be used at %s: computing features on the fly instead",
                human(size),
                human(limit),
                directory,
            )
            return cls(backbone)
        if opened is None:
            opened = open_dataset(root, require=[camera_key])
        if existing is None and prefix is not None:
            _seed_from_prefix(opened, directory, header, prefix, backbone)
        return cls._build(opened, root, directory, header, backbone, batch_size, progress)

    @classmethod
    def _build(
        cls,
        dataset: Any,
        root: Path,
        directory: Path,
        header: dict[str, Any],
        backbone: Any,
        batch_size: int,
        progress: bool,
    ) -> EmbeddingCache:
        from concurrent.futures import ThreadPoolExecutor

        import torch
        from tqdm import tqdm

        directory.mkdir(parents=True, exist_ok=True)
        fresh = header["frames_done"] == 0
        if fresh:  # the header comes last: files without a header are never taken for a cache
            (directory / HEADER).unlink(missing_ok=True)
        patches, pooled = (open_array(directory, header, name, "w+" if fresh else "r+") for name in ARRAYS)
        write_json(directory / HEADER, header)
        total = header["dataset"]["total_frames"]
        spans = _frame_spans(dataset, header["frames_done"])
        bar = tqdm(
            total=total,
            initial=header["frames_done"],
            unit="frame",
            desc="embedding cache",
            disable=not progress,
            dynamic_ncols=True,
        )
        # One thread decodes the next span while the backbone encodes this one (both release the GIL).
        # Spans are contiguous global frame ranges, so batches run across episode boundaries.
        with ThreadPoolExecutor(max_workers=1) as decoder:
            pending = decoder.submit(_decode_span, dataset, header["camera_key"], spans[0]) if spans else None
            queued, first = None, header["frames_done"]  # decoded frames not yet encoded, from global row first
            try:
                for k in range(len(spans)):
                    frames = pending.result()
                    pending = (
                        decoder.submit(_decode_span, dataset, header["camera_key"], spans[k + 1])
                        if k + 1 < len(spans)
                        else None
                    )
                    queued = frames if queued is None else torch.cat([queued, frames])
                    while len(queued) >= batch_size or (pending is None and len(queued)):
                        batch, queued = queued[:batch_size], queued[batch_size:]
                        image_patches, image_pooled = backbone.encode_images(batch)
                        rows = slice(first, first + len(batch))
                        patches[rows] = image_patches.float().cpu().numpy()
                        pooled[rows] = image_pooled.float().cpu().numpy()
                        patches.flush()
                        pooled.flush()
                        header["frames_done"] = first = rows.stop  # only once the rows are on disk: resume here
                        write_json(directory / HEADER, header)
                        bar.update(len(batch))
            finally:
                if pending is not None:
                    pending.cancel()
                bar.close()
                del patches, pooled
        cache = cls(backbone, directory, header)
        cache._ensure_text(root)
        logger.info("%s: embedding cache of %d frames built", directory, total)
        return cache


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


PREFIX_TOLERANCE = 2e-2  # |cached - recomputed| allowed on the checked rows of a prefix (fp16 storage: ~1e-3)


def _seed_from_prefix(dataset: Any, directory: Path, header: dict[str, Any], prefix: Path, backbone: Any) -> None:
    """Copy a prefix cache's rows into a new cache's files and mark them done (``header["frames_done"]``), when
    the prefix is complete, of the same camera and backbone, ends on one of ``dataset``'s episode boundaries and
    its first and last rows equal the backbone's features of ``dataset``'s frames there; else log why and leave
    the build to encode every frame."""
    import torch

    source = read_header(prefix)
    total = header["dataset"]["total_frames"]
    boundaries = {int(dataset.meta.episodes[e]["dataset_to_index"]) for e in range(dataset.meta.total_episodes)}
    reason = None
    if source is None:
        reason = "no cache there"
    elif source["frames_done"] < source["dataset"]["total_frames"]:
        reason = f"incomplete ({source['frames_done']} of {source['dataset']['total_frames']} frames)"
    elif source["camera_key"] != header["camera_key"] or source["backbone"] != header["backbone"]:
        reason = f"built for camera {source['camera_key']!r} and backbone {source['backbone']['fingerprint'][:12]}"
    elif source["frames_done"] > total or source["frames_done"] not in boundaries:
        reason = f"its {source['frames_done']} frames do not end on an episode boundary of this dataset"
    if reason is None:
        rows = source["frames_done"]
        patches, pooled = (open_array(prefix, source, name, "r") for name in ARRAYS)
        with torch.inference_mode():
            for row in (0, rows - 1):
                fresh_patches, fresh_pooled = backbone.encode_images(
                    _decode_span(dataset, header["camera_key"], (row, row + 1))
                )
                error = max(
                    float(np.abs(fresh_patches.float().cpu().numpy()[0] - patches[row]).max()),
                    float(np.abs(fresh_pooled.float().cpu().numpy()[0] - pooled[row]).max()),
                )
                if error > PREFIX_TOLERANCE:
                    reason = f"frame {row} differs from this dataset's by {error:.3g} (> {PREFIX_TOLERANCE})"
                    break
    if reason is not None:
        logger.warning("%s: prefix cache %s not used (%s); encoding every frame", directory, prefix, reason)
        return
    directory.mkdir(parents=True, exist_ok=True)
    (directory / HEADER).unlink(missing_ok=True)  # the header comes last
    out_patches, out_pooled = (open_array(directory, header, name, "w+") for name in ARRAYS)
    for first in range(0, rows, 4096):
        stop = min(first + 4096, rows)
        out_patches[first:stop], out_pooled[first:stop] = patches[first:stop], pooled[first:stop]
    out_patches.flush()
    out_pooled.flush()
    del out_patches, out_pooled
    header["frames_done"] = rows
    write_json(directory / HEADER, header)
    logger.info("%s: %d of %d frames copied from the prefix cache %s", directory, rows, total, prefix)


SPAN = 256  # frames decoded at once (one episode, or a piece of a long one)


def _frame_spans(dataset: Any, done: int) -> list[tuple[int, int]]:
    """[first, stop) global frame ranges from ``done`` on, within one episode and at most ``SPAN`` long."""
    spans = []
    for ep in range(dataset.meta.total_episodes):
        meta = dataset.meta.episodes[ep]
        start, stop = max(int(meta["dataset_from_index"]), done), int(meta["dataset_to_index"])
        spans += [(first, min(first + SPAN, stop)) for first in range(start, stop, SPAN)]
    return spans


def _decode_span(dataset: Any, camera_key: str, span: tuple[int, int]) -> Any:
    """uint8 (B, 3, H, W) frames ``span`` of ``camera_key``, decoded by LeRobot's video decoder."""
    from lerobot.datasets.video_utils import decode_video_frames

    from lcla_data.dataset import DatasetError

    first, stop = span
    rows = dataset.hf_dataset.with_format("numpy")[first:stop]
    ep = int(rows["episode_index"][0])
    video = Path(dataset.root) / dataset.meta.get_video_file_path(ep, camera_key)
    offset = float(dataset.meta.episodes[ep][f"videos/{camera_key}/from_timestamp"])
    stamps = [offset + float(t) for t in rows["timestamp"]]
    try:
        return decode_video_frames(video, stamps, dataset.tolerance_s, backend="pyav", return_uint8=True)
    except Exception as exc:
        raise DatasetError(
            f"{video}: could not decode frames {first}..{stop - 1} of episode {ep} ({type(exc).__name__}: {exc})"
        ) from exc


def dataset_prompts(root: str | Path) -> list[str]:
    """Every prompt of a dataset: its LeRobot tasks (``meta/tasks.parquet``) and its lcla prompt set."""
    from lcla_data import schema
    from lcla_data.dataset import all_prompts, read_meta, read_tasks

    prompt_set = read_meta(root, schema.PROMPTS_META, required=False)
    return sorted(set(read_tasks(root).values()) | (all_prompts(prompt_set) if prompt_set.get("goals") else set()))
