"""Embedding cache: a frozen backbone's features of a dataset's frames, computed once and memory-mapped.

A frozen backbone gives the same features for the same frame every epoch, so training reads them from
disk instead of running the vision tower again::

    from models.backbones import EmbeddingCache, load_backbone

    backbone = load_backbone("google/siglip2-base-patch16-224")
    cache = EmbeddingCache.build_or_open(dataset_root, "observation.images.ego", backbone)
    patches, pooled = cache.image_features(batch["index"], batch["observation.images.ego"])  # (B,N,D_img), (B,D)
    T, text_pooled = cache.text_features(batch["task"])                                     # (B,D_txt), (B,D)

* ``image_features(index, images)``: rows ``index`` (LeRobot's global frame ``index`` column) of the cache,
  as float tensors on the backbone's device. When the cache would not fit on disk, ``cache.cached`` is
  False and the same call runs the backbone on ``images`` (batched on-the-fly features), so a training
  loop is written once. ``cache.patches[i]`` / ``cache.pooled[i]`` are the raw fp16 memmap rows.
* ``text_features(prompts)``: each distinct prompt is encoded once per backbone and kept (the dataset's
  tasks and prompt set are encoded when the cache is opened and stored next to the image features).

On disk, one directory per (dataset, camera key, backbone), by default
``$LCLA_CACHE`` (else ``~/.cache/lcla/embeddings``) ``/<dataset name>-<path hash>/<camera key>/<family>-<backbone
fingerprint>``: ``header.json`` (what the cache was built from, array shapes, frames done), ``patches.f16``
and ``pooled.f16`` (raw float16 arrays, ``numpy.memmap``; no pickle) and ``text.safetensors``.
The dataset fingerprint covers ``meta/`` and ``data/`` file contents and the video files' names and sizes;
the backbone fingerprint its config, image processor config and weights hash.

Opening checks the header against the dataset, camera and backbone asked for:

* same dataset, camera and backbone, fewer frames done than the dataset holds: the build resumes;
* the dataset at the same root has changed (stale): the cache is rebuilt;
* built for another dataset (another root and fingerprint), camera or backbone, or an array file of the
  wrong size (truncated): a one-line ``CacheError`` naming the file and what was expected; nothing on
  disk is changed.

Before building, the size is logged; where it would not fit on disk (or exceeds ``max_bytes``) that is
logged too and the returned cache computes features on the fly.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

logger = logging.getLogger(__name__)

FORMAT = "lcla-embedding-cache"
VERSION = 1
HEADER = "header.json"
ARRAYS = {"patches": "patches.f16", "pooled": "pooled.f16"}
TEXT_FILE = "text.safetensors"
DISK_HEADROOM = 0.95  # use at most this fraction of the free space
TEXT_BATCH = 256


class CacheError(ValueError):
    """A cache directory is not the cache asked for; the message names the file and what was expected."""


def default_cache_root() -> Path:
    return Path(os.environ.get("LCLA_CACHE") or Path.home() / ".cache" / "lcla" / "embeddings").expanduser()


def dataset_fingerprint(root: str | Path) -> str:
    """SHA-256 of a LeRobot dataset's ``meta/`` and ``data/`` file contents and its video files' names and sizes."""
    root = Path(root)
    digest = hashlib.sha256()
    for path in sorted([*root.glob("meta/**/*"), *root.glob("data/**/*")]):
        if path.is_file():
            digest.update(f"{path.relative_to(root).as_posix()}\n".encode())
            with path.open("rb") as f:
                for block in iter(lambda: f.read(1 << 20), b""):
                    digest.update(block)
    for path in sorted(root.glob("videos/**/*")):
        if path.is_file():  # re-encoding a video changes its size; hashing gigabytes of video would not pay
            digest.update(f"{path.relative_to(root).as_posix()}:{path.stat().st_size}\n".encode())
    return digest.hexdigest()


def _write_json(path: Path, payload: dict[str, Any]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(payload, indent=1))
    os.replace(tmp, path)


def _free_bytes(directory: Path) -> int:
    existing = directory
    while not existing.exists():
        existing = existing.parent
    return shutil.disk_usage(existing).free


def _human(num_bytes: float) -> str:
    for unit in ("B", "KB", "MB", "GB", "TB"):
        if num_bytes < 1000 or unit == "TB":
            return f"{num_bytes:.1f} {unit}" if unit != "B" else f"{int(num_bytes)} B"
        num_bytes /= 1000
    return f"{num_bytes:.1f} TB"


class EmbeddingCache:
    """Image features of one (dataset, camera key, backbone), memory-mapped fp16, and text features per prompt.

    Build or open one with ``EmbeddingCache.build_or_open``; ``cached`` is False when features are computed
    on the fly instead (the cache would not fit on disk)."""

    def __init__(self, backbone: Any, directory: Path | None = None, header: dict[str, Any] | None = None) -> None:
        self.backbone = backbone
        self.directory = directory
        self.header = header
        self.patches: np.memmap | None = None
        self.pooled: np.memmap | None = None
        self._text: dict[str, tuple[Any, Any]] = {}
        if header is not None and directory is not None:
            self.patches, self.pooled = (self._map(name, "r") for name in ARRAYS)
            self._load_text()

    @property
    def cached(self) -> bool:
        return self.patches is not None

    def __len__(self) -> int:
        return 0 if self.patches is None else len(self.patches)

    # --- reading
    def image_features(self, index: Any, images: Any = None) -> tuple[Any, Any]:
        """(patches (B, N, D_img), pooled (B, D)) of frames ``index`` (global frame indices), float, on the
        backbone's device; computed from ``images`` when ``cached`` is False."""
        import torch

        if not self.cached:
            if images is None:
                raise CacheError("image_features: this cache computes features on the fly (it did not fit on "
                                 "disk); pass the batch's images")
            return self.backbone.encode_images(images)
        rows = torch.as_tensor(index).reshape(-1).cpu().numpy().astype(np.int64)
        bad = rows[(rows < 0) | (rows >= len(self))]
        if bad.size:
            raise CacheError(f"{self.directory}: frame index {int(bad[0])} out of range; the cache holds frames "
                             f"0..{len(self) - 1}")
        order = np.argsort(rows)  # sorted reads are sequential on disk
        patches, pooled = np.empty((len(rows), *self.patches.shape[1:]), np.float16), np.empty(
            (len(rows), self.pooled.shape[1]), np.float16)
        patches[order], pooled[order] = self.patches[rows[order]], self.pooled[rows[order]]
        device, dtype = self.backbone.device, self.backbone.dtype
        return (torch.from_numpy(patches).to(device, dtype), torch.from_numpy(pooled).to(device, dtype))

    def text_features(self, prompts: list[str]) -> tuple[Any, Any]:
        """(T (B, D_txt), pooled (B, D)) of ``prompts``, each distinct prompt encoded once and kept."""
        import torch

        prompts = [prompts] if isinstance(prompts, str) else list(prompts)
        self._encode_prompts([p for p in dict.fromkeys(prompts) if p not in self._text])
        device = self.backbone.device
        return (torch.stack([self._text[p][0] for p in prompts]).to(device),
                torch.stack([self._text[p][1] for p in prompts]).to(device))

    def _encode_prompts(self, prompts: list[str]) -> None:
        for start in range(0, len(prompts), TEXT_BATCH):
            chunk = prompts[start:start + TEXT_BATCH]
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
        tensors = {"T": torch.stack([self._text[p][0] for p in prompts]).contiguous(),
                   "pooled": torch.stack([self._text[p][1] for p in prompts]).contiguous()}
        tmp = self.directory / (TEXT_FILE + ".tmp")
        save_file(tensors, str(tmp), metadata={"prompts": json.dumps(prompts), "backbone": self.header["backbone"]
                                               ["fingerprint"]})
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
            raise CacheError(f"{path}: not a readable text-feature file ({type(exc).__name__}: {exc}); "
                             f"expected the safetensors file this cache wrote") from exc
        if meta.get("backbone") != self.header["backbone"]["fingerprint"] or len(prompts) != len(text):
            raise CacheError(f"{path}: built for another backbone or inconsistent ({len(prompts)} prompts, "
                             f"{len(text)} rows); expected backbone {self.header['backbone']['fingerprint'][:12]}")
        self._text.update({p: (text[i], pooled[i]) for i, p in enumerate(prompts)})

    # --- files
    def _map(self, name: str, mode: str) -> np.memmap:
        spec = self.header["arrays"][name]
        path = self.directory / spec["file"]
        shape = tuple(spec["shape"])
        if mode != "w+":
            expected = int(np.prod(shape)) * np.dtype(np.float16).itemsize
            found = path.stat().st_size if path.is_file() else None
            if found != expected:
                raise CacheError(f"{path}: holds {'no file' if found is None else f'{found} bytes'}, expected "
                                 f"{expected} bytes ({shape} float16, as {self.directory / HEADER} lists); "
                                 f"truncated or corrupt: delete {self.directory} to rebuild")
        return np.memmap(path, dtype=np.float16, mode=mode, shape=shape)

    # --- building
    @classmethod
    def build_or_open(cls, dataset_root: str | Path, camera_key: str, backbone: Any,
                      directory: str | Path | None = None, batch_size: int = 32, max_bytes: int | None = None,
                      progress: bool = True) -> EmbeddingCache:
        """The cache of ``camera_key``'s frames of the dataset at ``dataset_root`` under ``backbone``.

        Opens a complete cache, resumes a partial one, rebuilds a stale one, or builds it (``batch_size``
        frames per backbone call). ``directory``: where the cache lives (default under
        ``default_cache_root()``). ``max_bytes``: the most disk it may take; beyond it (or the free space)
        the returned cache computes features on the fly."""
        from lcla_data.dataset import DatasetError, open_dataset, read_info, require_features

        root = Path(dataset_root).resolve()
        info = read_info(root)
        require_features(root, info, [camera_key])
        if info["features"][camera_key]["dtype"] != "video":
            raise DatasetError(f"{root / 'meta' / 'info.json'}: feature {camera_key!r} has dtype "
                               f"{info['features'][camera_key]['dtype']!r}, expected 'video'")
        backbone_fp = backbone.fingerprint()
        if directory is None:
            directory = (default_cache_root() / f"{root.name}-{hashlib.sha256(str(root).encode()).hexdigest()[:8]}"
                         / camera_key / f"{backbone.family}-{backbone_fp[:16]}")
        directory = Path(directory)
        wanted = cls._header(root, dataset_fingerprint(root), int(info["total_frames"]), camera_key, backbone)
        existing = cls._read_header(directory)
        if existing is not None and cls._check(directory, existing, wanted) == "stale":
            logger.warning("%s: stale embedding cache (the dataset at %s changed since it was built); rebuilding",
                           directory, root)
            existing = None
        if existing is not None:
            cache = cls(backbone, directory, existing)  # checks the array files' sizes
            if existing["frames_done"] >= existing["dataset"]["total_frames"]:
                logger.info("%s: embedding cache of %d frames opened", directory, existing["frames_done"])
                cache._ensure_text(root)
                return cache
            logger.info("%s: resuming the embedding cache at frame %d of %d", directory, existing["frames_done"],
                        existing["dataset"]["total_frames"])
            header = existing
        else:
            header = wanted
        size = sum(int(np.prod(a["shape"])) * 2 for a in header["arrays"].values())
        limit = min(_free_bytes(directory) * DISK_HEADROOM, max_bytes if max_bytes is not None else float("inf"))
        needed = size if existing is None else 0  # a partial cache already holds its full-size files
        frames, num_patches, image_dim = header["arrays"]["patches"]["shape"]
        logger.info("embedding cache for %s [%s] under %s: %d frames x (%d x %d + %d) float16 = %s at %s", root,
                    camera_key, backbone.name_or_path, frames, num_patches, image_dim,
                    header["arrays"]["pooled"]["shape"][1], _human(size), directory)
        if needed > limit:
            logger.warning("embedding cache would take %s but only %s may be used at %s: computing features on "
                           "the fly instead", _human(size), _human(limit), directory)
            return cls(backbone)
        dataset = open_dataset(root, require=[camera_key])
        cache = cls._build(dataset, directory, header, backbone, batch_size, progress)
        return cache

    @staticmethod
    def _header(root: Path, fingerprint: str, total_frames: int, camera_key: str, backbone: Any) -> dict[str, Any]:
        dims = backbone.dims
        return {
            "format": FORMAT, "version": VERSION,
            "dataset": {"root": str(root), "fingerprint": fingerprint, "total_frames": total_frames},
            "camera_key": camera_key,
            "backbone": {"name_or_path": backbone.name_or_path, "family": backbone.family,
                         "fingerprint": backbone.fingerprint(), "weights_hash": backbone.weights_hash()},
            "arrays": {
                "patches": {"file": ARRAYS["patches"], "dtype": "float16",
                            "shape": [total_frames, dims.num_patches, dims.image_dim]},
                "pooled": {"file": ARRAYS["pooled"], "dtype": "float16", "shape": [total_frames, dims.embed_dim]},
            },
            "frames_done": 0,
        }

    @staticmethod
    def _read_header(directory: Path) -> dict[str, Any] | None:
        path = directory / HEADER
        if not path.is_file():
            return None
        try:
            header = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise CacheError(f"{path}: not valid JSON ({exc}); expected an lcla embedding cache header") from exc
        if not isinstance(header, dict) or header.get("format") != FORMAT or header.get("version") != VERSION:
            found = header.get("format") if isinstance(header, dict) else type(header).__name__
            raise CacheError(f"{path}: format is {found!r}, expected {FORMAT!r} version {VERSION}")
        return header

    @staticmethod
    def _check(directory: Path, found: dict[str, Any], wanted: dict[str, Any]) -> str:
        """``ok`` or ``stale``; raise for a cache of another dataset, camera or backbone."""
        path = directory / HEADER
        if found.get("camera_key") != wanted["camera_key"]:
            raise CacheError(f"{path}: built for camera key {found.get('camera_key')!r}, expected "
                             f"{wanted['camera_key']!r}")
        fb, wb = found.get("backbone", {}), wanted["backbone"]
        if fb.get("fingerprint") != wb["fingerprint"]:
            raise CacheError(f"{path}: built for backbone {fb.get('name_or_path')!r} (fingerprint "
                             f"{str(fb.get('fingerprint'))[:12]}), expected {wb['name_or_path']!r} (fingerprint "
                             f"{wb['fingerprint'][:12]})")
        fd, wd = found.get("dataset", {}), wanted["dataset"]
        if fd.get("fingerprint") == wd["fingerprint"]:
            if found.get("arrays") != wanted["arrays"]:
                raise CacheError(f"{path}: arrays {found.get('arrays')}, expected {wanted['arrays']}")
            return "ok"
        if fd.get("root") == wd["root"]:
            return "stale"
        raise CacheError(f"{path}: built for dataset {fd.get('root')} (fingerprint {str(fd.get('fingerprint'))[:12]}), "
                         f"expected {wd['root']} (fingerprint {wd['fingerprint'][:12]})")

    @classmethod
    def _build(cls, dataset: Any, directory: Path, header: dict[str, Any], backbone: Any, batch_size: int,
               progress: bool) -> EmbeddingCache:
        from lerobot.datasets.video_utils import decode_video_frames
        from tqdm import tqdm

        from lcla_data.dataset import DatasetError

        directory.mkdir(parents=True, exist_ok=True)
        fresh = header["frames_done"] == 0
        if fresh:  # the header comes last: files without a header are never taken for a cache
            (directory / HEADER).unlink(missing_ok=True)
        writer = cls(backbone)
        writer.directory, writer.header = directory, header
        patches, pooled = (writer._map(name, "w+" if fresh else "r+") for name in ARRAYS)
        _write_json(directory / HEADER, header)
        camera_key = header["camera_key"]
        root = Path(header["dataset"]["root"])
        table = dataset.hf_dataset.with_format("numpy")
        done, total = header["frames_done"], header["dataset"]["total_frames"]
        bar = tqdm(total=total, initial=done, unit="frame", desc="embedding cache", disable=not progress,
                   dynamic_ncols=True)
        try:
            for ep in range(dataset.meta.total_episodes):
                meta = dataset.meta.episodes[ep]
                start, stop = int(meta["dataset_from_index"]), int(meta["dataset_to_index"])
                if stop <= done:
                    continue
                video = root / dataset.meta.get_video_file_path(ep, camera_key)
                offset = float(meta[f"videos/{camera_key}/from_timestamp"])
                for first in range(max(start, done), stop, batch_size):
                    last = min(first + batch_size, stop)
                    stamps = [offset + float(t) for t in table[first:last]["timestamp"]]
                    try:
                        frames = decode_video_frames(video, stamps, dataset.tolerance_s, backend="pyav",
                                                     return_uint8=True)
                    except Exception as exc:
                        raise DatasetError(f"{video}: could not decode frames {first}..{last - 1} of episode {ep} "
                                           f"({type(exc).__name__}: {exc})") from exc
                    image_patches, image_pooled = backbone.encode_images(frames)
                    patches[first:last] = image_patches.float().cpu().numpy()
                    pooled[first:last] = image_pooled.float().cpu().numpy()
                    patches.flush()
                    pooled.flush()
                    header["frames_done"] = done = last  # only after the rows are on disk: a resume starts here
                    _write_json(directory / HEADER, header)
                    bar.update(last - first)
        finally:
            bar.close()
            del patches, pooled
        cache = cls(backbone, directory, header)
        cache._ensure_text(root)
        logger.info("%s: embedding cache of %d frames built", directory, total)
        return cache


def dataset_prompts(root: str | Path) -> list[str]:
    """Every prompt of a dataset: its LeRobot tasks (``meta/tasks.parquet``) and its lcla prompt set."""
    import pyarrow.parquet as pq

    from lcla_data import schema
    from lcla_data.dataset import all_prompts, read_meta

    root = Path(root)
    tasks = pq.read_table(root / "meta" / "tasks.parquet").to_pandas().index
    prompt_set = read_meta(root, schema.PROMPTS_META, required=False)
    return sorted({str(t) for t in tasks} | (all_prompts(prompt_set) if prompt_set.get("goals") else set()))
