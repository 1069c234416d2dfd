"""The embedding cache's files: header, fp16 arrays, fingerprints, lock (``cache.py`` is the cache itself).

A cache directory holds ``header.json`` (what it was built from, array shapes, frames done),
``patches.f16`` and ``pooled.f16`` (raw float16 arrays for ``numpy.memmap``) and ``text.safetensors``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = "lcla-embedding-cache"
VERSION = 1
HEADER = "header.json"
ARRAYS = {"patches": "patches.f16", "pooled": "pooled.f16"}
TEXT_FILE = "text.safetensors"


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


def write_json(path: Path, payload: dict[str, Any]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(payload, indent=1))
    os.replace(tmp, path)


@contextlib.contextmanager
def build_lock(directory: Path) -> Iterator[None]:
    """An exclusive ``flock`` on ``<directory>/.lock`` (none where the directory cannot be written)."""
    import fcntl

    try:
        directory.mkdir(parents=True, exist_ok=True)
        handle = (directory / ".lock").open("a")
    except OSError:
        yield
        return
    with handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def free_bytes(directory: Path) -> int:
    existing = directory
    while not existing.exists():
        existing = existing.parent
    return shutil.disk_usage(existing).free


def human(num_bytes: float) -> str:
    for unit in ("B", "KB", "MB", "GB", "TB"):
        if num_bytes < 1000 or unit == "TB":
            return f"{num_bytes:.1f} {unit}" if unit != "B" else f"{int(num_bytes)} B"
        num_bytes /= 1000
    return f"{num_bytes:.1f} TB"


def make_header(root: Path, fingerprint: str, total_frames: int, camera_key: str, backbone: Any) -> dict[str, Any]:
    dims = backbone.dims
    return {
        "format": FORMAT,
        "version": VERSION,
        "dataset": {"root": str(root), "fingerprint": fingerprint, "total_frames": total_frames},
        "camera_key": camera_key,
        "backbone": {
            "name_or_path": backbone.name_or_path,
            "family": backbone.family,
            "fingerprint": backbone.fingerprint(),
            "weights_hash": backbone.weights_hash(),
        },
        "arrays": {
            "patches": {
                "file": ARRAYS["patches"],
                "dtype": "float16",
                "shape": [total_frames, dims.num_patches, dims.image_dim],
            },
            "pooled": {"file": ARRAYS["pooled"], "dtype": "float16", "shape": [total_frames, dims.embed_dim]},
        },
        "frames_done": 0,
    }


def read_header(directory: Path) -> dict[str, Any] | None:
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


def check_header(directory: Path, found: dict[str, Any], wanted: dict[str, Any]) -> str:
    """``ok`` or ``stale``; raise for a cache of another dataset, camera or backbone."""
    path = directory / HEADER
    if found.get("camera_key") != wanted["camera_key"]:
        raise CacheError(f"{path}: built for camera key {found.get('camera_key')!r}, expected {wanted['camera_key']!r}")
    fb, wb = found.get("backbone", {}), wanted["backbone"]
    if fb.get("fingerprint") != wb["fingerprint"]:
        raise CacheError(
            f"{path}: built for backbone {fb.get('name_or_path')!r} (fingerprint "
            f"{str(fb.get('fingerprint'))[:12]}), expected {wb['name_or_path']!r} (fingerprint "
            f"{wb['fingerprint'][:12]})"
        )
    fd, wd = found.get("dataset", {}), wanted["dataset"]
    if fd.get("fingerprint") == wd["fingerprint"]:
        if found.get("arrays") != wanted["arrays"]:
            raise CacheError(f"{path}: arrays {found.get('arrays')}, expected {wanted['arrays']}")
        return "ok"
    if fd.get("root") == wd["root"]:
        return "stale"
    raise CacheError(
        f"{path}: built for dataset {fd.get('root')} (fingerprint {str(fd.get('fingerprint'))[:12]}), "
        f"expected {wd['root']} (fingerprint {wd['fingerprint'][:12]}); a cache directory (--cache_dir) holds one "
        "dataset's caches: give this dataset its own, or leave --cache_dir unset (one directory per dataset)"
    )


def open_array(directory: Path, header: dict[str, Any], name: str, mode: str) -> np.memmap:
    """The memmap of array ``name`` (``patches`` or ``pooled``); raise naming the file if its size is wrong."""
    spec = header["arrays"][name]
    path = directory / spec["file"]
    shape = tuple(spec["shape"])
    if mode != "w+":
        expected = int(np.prod(shape)) * np.dtype(np.float16).itemsize
        found = path.stat().st_size if path.is_file() else None
        if found != expected:
            raise CacheError(
                f"{path}: holds {'no file' if found is None else f'{found} bytes'}, expected "
                f"{expected} bytes ({shape} float16, as {directory / HEADER} lists); "
                f"truncated or corrupt: delete {directory} to rebuild"
            )
    return np.memmap(path, dtype=np.float16, mode=mode, shape=shape)
