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

On disk, one directory per (dataset, camera key, backbone: ``plan.default_directory``), by default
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
logged too and the returned cache computes features on the fly. The arrays are written by ``build.py``
(``encode_frames``, ``seed_from_prefix``).

Several views (a frame and its augmented copies) at paper scale need more than a disk holds: 52k frames x 5 views x
196 patches x 768 x fp16 is about 79 GB. ``plan.plan_caches`` decides, before anything is built, which views are
cached and which the backbone computes every step, and says it in one log line (what the cache needs, what is
free): ``all`` (every view cached), ``camera`` (the policy's camera view cached, the augmented views on the fly: a
fifth of the disk) or ``on_the_fly`` (nothing cached); ``lcla-train --cache_views`` picks one or lets ``auto`` take
the first that fits.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .build import encode_frames, seed_from_prefix
from .cache_format import (
    ARRAYS,
    TEXT_FILE,
    CacheError,
    build_lock,
    check_header,
    dataset_fingerprint,
    free_bytes,
    human,
    make_header,
    open_array,
    read_header,
)
from .plan import DISK_HEADROOM, default_directory

if TYPE_CHECKING:
    import torch

    from models.backbones.base import Backbone

logger = logging.getLogger(__name__)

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

    # --- building (the arrays are written by ``build.py``)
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
            seed_from_prefix(opened, directory, header, prefix, backbone)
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
        encode_frames(dataset, directory, header, backbone, batch_size, progress)
        cache = cls(backbone, directory, header)
        cache._ensure_text(root)
        logger.info("%s: embedding cache of %d frames built", directory, header["dataset"]["total_frames"])
        return cache


def dataset_prompts(root: str | Path) -> list[str]:
    """Every prompt of a dataset: its LeRobot tasks (``meta/tasks.parquet``) and its lcla prompt set."""
    from lcla_data import schema
    from lcla_data.dataset import all_prompts, read_meta, read_tasks

    prompt_set = read_meta(root, schema.PROMPTS_META, required=False)
    return sorted(set(read_tasks(root).values()) | (all_prompts(prompt_set) if prompt_set.get("goals") else set()))
