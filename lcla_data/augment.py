"""``lcla-augment``: four augmented views of every recorded frame, written as a new LeRobot dataset.

Layout decision: the augmented dataset has the same episodes, frames, indices and features as its
source plus one extra camera per view, ``observation.images.<camera>_aug0`` .. ``_aug3`` (videos).
So frame ``i`` of the output holds the original image and its four views side by side, any LeRobot
loader reads it unchanged, and a trainer that wants "52k steps -> 260k samples" draws the camera key
per sample (``lcla_data.schema.augmented_key``). The original camera's video files are copied
unchanged (no second lossy encode); the per-frame data is the source's, renumbered when
``--episodes`` picks a subset.

The views follow the paper ("random combinations of cropping, colour jitter, contrast and sharpness
changes, blurring, perspective distortion, noise injection, and random erasing"): the recipe and its batched
transforms are ``lcla_data.augmentations`` (``RECIPE``, ``augment_views``). Randomness is seeded per (seed,
episode, view): the output does not depend on how many episodes are processed or in which order.

Each view stream is computed and encoded in its own thread (torch and PyAV release the GIL in their
kernels, so the threads share the cores) while the main thread decodes the next episode and copies
its rows; each view is one continuous video per ``video_files_size_in_mb`` (no re-concatenation per
episode).

With ``--executor.tasks`` N > 1 (or a cluster executor, ``lcla_data.engine``) the selected episodes are cut into
N contiguous ranges, one engine task each: task ``i`` augments its range into ``<dst>.partial/shard-XX`` (a
dataset of its own, written as above), and once all are complete the shards are published as one dataset by
renaming their files (``lcla_data.shards.publish_shards``, as ``lcla-record`` publishes its shards). Views are
seeded per source episode, so the frames are those of a one-task run. A task killed mid-way is redone from the
start of its range by the next ``--resume true``; finished ranges are skipped.

Usage::

    lcla-augment --src outputs/datasets/room_a_demo --dst outputs/datasets/room_a_demo_aug
    lcla-augment --src outputs/datasets/room_a_paper --executor.tasks 64 --executor.type slurm
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from . import schema
from .augmentations import RECIPE, augmented_view
from .cli import check_choices, run_cli
from .dataset import (
    DatasetError,
    check_dataset,
    read_episodes,
    read_info,
    read_meta,
    require_features,
    video_file,
    write_meta,
)
from .engine import ExecutorConfig, Stage, clear_engine_dir, engine_dir, run_stage
from .integrity import EPISODES_DIR, episodes_files
from .shards import publish_shards
from .video import BufferedVideoEncoder, VideoConfig, add_video_stream, decode_frames, encode_frames

logger = logging.getLogger(__name__)


@dataclass
class AugmentConfig:
    """``lcla-augment`` settings. Most often changed: ``src``, ``dst``, ``seed``."""

    src: Path = Path("outputs/datasets/room_a_expert")  # a dataset written by lcla-record
    dst: Path | None = None  # the augmented dataset (must not exist); None: <src>_aug
    num_views: int = schema.NUM_AUGMENTED_VIEWS  # augmented views per frame (paper: four)
    seed: int = 0  # views are seeded per (seed, episode, view)
    camera: str = schema.DEFAULT_CAMERA  # the camera to augment
    episodes: list[int] | None = None  # a subset of episodes, renumbered from 0 (None: all)
    video: VideoConfig = field(default_factory=VideoConfig)  # encoding of the views
    progress: bool = True  # progress bar in views/s
    resume: bool = False  # continue an interrupted run of several tasks (same settings): finished ranges are kept
    # where the frames are augmented: --executor.tasks N > 1 or a cluster cuts the episodes into N ranges
    executor: ExecutorConfig = field(default_factory=ExecutorConfig)


# ------------------------------------------------------------------------------------------ writing
class _ViewStream:
    """One augmented camera: a continuous video per ``max_mb`` (a new file once it is reached)."""

    def __init__(self, root: Path, info: dict[str, Any], key: str, video: VideoConfig, max_mb: float):
        self.root, self.info, self.key, self.max_mb = root, info, key, max_mb
        self.encoder = video.rgb_encoder()
        self.chunk, self.file, self.frames = 0, -1, 0
        self.container = self.stream = self.path = None
        self.pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"lcla-encode-{key}")
        self.pending: Future | None = None

    def _open_next(self, size: tuple[int, int]) -> None:
        import av

        self.close_file()
        self.file += 1
        if self.file == self.info["chunks_size"]:
            self.chunk, self.file = self.chunk + 1, 0
        self.path = self.root / self.info["video_path"].format(
            video_key=self.key, chunk_index=self.chunk, file_index=self.file
        )
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.container = av.open(str(self.path), "w")
        self.stream = add_video_stream(self.container, self.encoder, self.info["fps"], size, threads=1)
        self.frames = 0

    def _augment_and_encode(self, frames, seed: list[int], view: int) -> dict[str, Any]:
        frames = augmented_view(frames, seed, view, channels_last=True).numpy()
        if self.container is None or self.path.stat().st_size >= self.max_mb * 1e6:
            self._open_next(frames.shape[1:3])
        start = self.frames
        encode_frames(self.container, self.stream, frames, start, self.info["fps"])
        self.frames += len(frames)
        stats = BufferedVideoEncoder._stats(list(frames) if len(frames) > 1 else [frames[0]] * 2)
        fps = self.info["fps"]
        return {
            f"videos/{self.key}/chunk_index": self.chunk,
            f"videos/{self.key}/file_index": self.file,
            f"videos/{self.key}/from_timestamp": start / fps,
            f"videos/{self.key}/to_timestamp": (start + len(frames)) / fps,
            **{
                f"stats/{self.key}/{k}": (v.tolist() if k == "count" else (v.reshape(-1, 1, 1) / 255.0).tolist())
                for k, v in stats.items()
            },
        }

    def submit(self, frames, seed: list[int], view: int) -> Future:
        """Compute view ``view`` of an episode's uint8 (n, 3, h, w) frames and encode it after the previous
        episode's; the future holds the episode's meta columns of this camera."""
        if self.pending is not None:
            self.pending.result()  # at most one episode per view waits (memory), and errors surface here
        self.pending = self.pool.submit(self._augment_and_encode, frames, seed, view)
        return self.pending

    def close_file(self) -> None:
        if self.container is not None:
            for packet in self.stream.encode():
                self.container.mux(packet)
            self.container.close()
            self.container = None

    def close(self) -> None:
        self.pool.shutdown(wait=True)
        self.close_file()


class _DataWriter:
    """The selected episodes' per-frame rows, renumbered, packed into data files of ``max_mb``."""

    def __init__(self, src: Path, dst: Path, info: dict[str, Any], max_mb: float):
        self.src, self.dst, self.info, self.max_mb = src, dst, info, max_mb
        self.cache: tuple[Path, Any] | None = None
        self.parts: list[Any] = []
        self.bytes, self.chunk, self.file, self.frames = 0, 0, 0, 0

    def _source_table(self, path: Path):
        import pyarrow.parquet as pq

        if self.cache is None or self.cache[0] != path:
            self.cache = (path, pq.read_table(path))
        return self.cache[1]

    def add(self, row: dict[str, Any], episode: int) -> dict[str, Any]:
        """Append source episode ``row`` as episode ``episode``; returns its data and index columns."""
        import pyarrow as pa
        import pyarrow.compute as pc

        path = self.src / self.info["data_path"].format(
            chunk_index=row["data/chunk_index"], file_index=row["data/file_index"]
        )
        table = self._source_table(path)
        table = table.filter(pc.equal(table["episode_index"], row["episode_index"])).sort_by("index")
        n = len(table)
        renumbered = (("episode_index", np.full(n, episode)), ("index", np.arange(self.frames, self.frames + n)))
        for name, values in renumbered:
            i = table.schema.get_field_index(name)
            table = table.set_column(i, table.schema.field(i), pa.array(values, table.schema.field(i).type))
        if self.parts and self.bytes + table.nbytes > self.max_mb * 1e6:
            self.flush()
        self.parts.append(table)
        self.bytes += table.nbytes
        out = {
            "data/chunk_index": self.chunk,
            "data/file_index": self.file,
            "dataset_from_index": self.frames,
            "dataset_to_index": self.frames + n,
        }
        self.frames += n
        return out

    def flush(self) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        if not self.parts:
            return
        path = self.dst / self.info["data_path"].format(chunk_index=self.chunk, file_index=self.file)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.concat_tables(self.parts), path, compression="snappy")
        self.parts, self.bytes = [], 0
        self.file += 1
        if self.file == self.info["chunks_size"]:
            self.chunk, self.file = self.chunk + 1, 0


def _index_stats(row: dict[str, Any], episode: int, start: int, features: dict[str, Any]) -> dict[str, Any]:
    """The episode's ``stats/episode_index/*`` and ``stats/index/*`` columns after renumbering."""
    from lerobot.datasets.compute_stats import compute_episode_stats

    n = int(row["length"])
    stats = compute_episode_stats(
        {"episode_index": np.full(n, episode), "index": np.arange(start, start + n)},
        {k: features[k] for k in ("episode_index", "index")},
    )
    return {
        f"stats/{k}/{s}": np.asarray(v).tolist()
        for k, kv in stats.items()
        for s, v in kv.items()
        if f"stats/{k}/{s}" in row
    }


def _write_meta(
    src: Path, work: Path, info: dict[str, Any], rows: list[dict[str, Any]], view_keys: list[str], video: VideoConfig
) -> None:
    """``meta/episodes``, ``info.json``, ``stats.json`` and ``tasks.parquet`` of the augmented dataset."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    from lerobot.datasets.compute_stats import aggregate_stats
    from lerobot.datasets.io_utils import write_stats
    from lerobot.datasets.video_utils import get_video_info
    from lerobot.utils.utils import unflatten_dict

    source_schema = pq.read_schema(episodes_files(src)[0][0]).remove_metadata()
    old = pa.Table.from_pylist([{k: r[k] for k in source_schema.names} for r in rows], schema=source_schema)
    new = pa.Table.from_pylist([{k: v for k, v in r.items() if k not in source_schema.names} for r in rows])
    table = old
    for name in new.column_names:
        table = table.append_column(new.schema.field(name), new.column(name))
    path = work / EPISODES_DIR / "chunk-000" / "file-000.parquet"
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path, compression="snappy")

    stats = [
        unflatten_dict({k.removeprefix("stats/"): np.asarray(v) for k, v in r.items() if k.startswith("stats/")})
        for r in rows
    ]
    write_stats(aggregate_stats(stats), work)
    shutil.copy2(src / "meta" / "tasks.parquet", work / "meta" / "tasks.parquet")
    camera = info["features"]
    for key in view_keys:
        first = work / info["video_path"].format(video_key=key, chunk_index=0, file_index=0)
        camera[key]["info"] = {**get_video_info(first, video_encoder=video.rgb_encoder()), "is_depth_map": False}
    info.update(
        total_episodes=len(rows), total_frames=int(sum(r["length"] for r in rows)), splits={"train": f"0:{len(rows)}"}
    )
    write_meta(work, "meta/info.json", info)


def augment_dataset(cfg: AugmentConfig) -> Path:
    """Write ``cfg.dst``: the episodes of ``cfg.src`` with ``cfg.num_views`` augmented camera keys. Returns it.

    ``src`` is only read; ``dst`` is assembled in ``<dst>.partial`` and renamed when complete.
    """
    import torch
    from lerobot.datasets.utils import DEFAULT_DATA_FILE_SIZE_IN_MB, DEFAULT_VIDEO_FILE_SIZE_IN_MB
    from tqdm import tqdm

    torch.set_num_threads(1)  # one thread per view stream augments and encodes it
    check_choices(cfg)
    src, camera, num_views, seed = Path(cfg.src), cfg.camera, cfg.num_views, cfg.seed
    dst = Path(cfg.dst) if cfg.dst is not None else src.with_name(src.name + "_aug")
    if dst.exists():
        raise FileExistsError(f"{dst}: already exists; choose another --dst or remove it")
    key = schema.image_key(camera)
    source_info = read_info(src)
    require_features(src, source_info, [key])
    if source_info["features"][key]["dtype"] != "video":
        raise DatasetError(
            f"{src / 'meta' / 'info.json'}: feature {key!r} has dtype "
            f"{source_info['features'][key]['dtype']!r}, expected 'video'"
        )
    check_dataset(src)
    episodes = read_episodes(src)
    selected = list(cfg.episodes) if cfg.episodes is not None else list(range(len(episodes)))
    bad = [e for e in selected if not 0 <= e < len(episodes)]
    if bad or not selected:
        raise DatasetError(
            f"{src}: episodes {selected} out of range or empty; the dataset has {len(episodes)} episodes"
        )

    view_keys = [schema.augmented_key(v, camera) for v in range(num_views)]
    info = {
        **source_info,
        "data_files_size_in_mb": DEFAULT_DATA_FILE_SIZE_IN_MB,
        "video_files_size_in_mb": DEFAULT_VIDEO_FILE_SIZE_IN_MB,
        "features": {
            **source_info["features"],
            **{k: {kk: vv for kk, vv in source_info["features"][key].items() if kk != "info"} for k in view_keys},
        },
    }
    fps = int(info["fps"])
    work = dst.with_name(dst.name + ".partial")
    shutil.rmtree(work, ignore_errors=True)
    streams = [_ViewStream(work, info, k, cfg.video, DEFAULT_VIDEO_FILE_SIZE_IN_MB) for k in view_keys]
    data = _DataWriter(src, work, info, DEFAULT_DATA_FILE_SIZE_IN_MB)
    total = sum(int(episodes[e]["length"]) for e in selected)
    bar = tqdm(total=total * num_views, unit="view", desc="augment", disable=not cfg.progress, dynamic_ncols=True)
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    pending: list[list[Future]] = []
    copied: set[Path] = set()
    try:
        for j, ep in enumerate(selected):
            row = dict(episodes[ep])
            video = video_file(src, source_info, row, key)
            frames = decode_frames(video, float(row[f"videos/{key}/from_timestamp"]), int(row["length"]), fps)
            if video not in copied:  # the original camera: the source's file, unchanged
                target = work / video.relative_to(src)
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(video, target)
                copied.add(video)
            start = data.frames
            row.update(data.add(row, j), episode_index=j)
            row.update({"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
            row.update(_index_stats(episodes[ep], j, start, info["features"]))
            chw = torch.from_numpy(frames).permute(0, 3, 1, 2).float()  # converted once for the four views
            pending.append([stream.submit(chw, [seed, ep], v) for v, stream in enumerate(streams)])
            rows.append(row)
            bar.update(int(row["length"]) * num_views)
        for stream in streams:
            stream.close()
        for row, futures in zip(rows, pending, strict=True):
            for f in futures:
                row.update(f.result())
        data.flush()
        _write_meta(src, work, info, rows, view_keys, cfg.video)
        for name in (schema.PROMPTS_META, schema.ROOM_META):
            payload = read_meta(src, name, required=False)
            if payload:
                write_meta(work, name, payload)
        write_meta(
            work,
            schema.AUGMENT_META,
            {
                "source": str(src),
                "num_views": num_views,
                "seed": seed,
                "camera": camera,
                "view_keys": view_keys,
                "episodes": selected,
                "transform": RECIPE,
                "wall_seconds": round(time.perf_counter() - t0, 2),
            },
        )
        check_dataset(work)  # files, meta/episodes pointers (lcla_data.integrity) and LeRobot's metadata loader
    except BaseException:
        for stream in streams:
            stream.pool.shutdown(wait=True, cancel_futures=True)
            stream.close_file()
        shutil.rmtree(work, ignore_errors=True)  # no partial output left behind
        raise
    finally:
        bar.close()
    work.rename(dst)
    return dst


# ---------------------------------------------------------------------------------------------- engine
PLAN_FIELDS = ("src", "num_views", "seed", "camera", "episodes", "video")  # a --resume must repeat them


def _destination(cfg: AugmentConfig) -> Path:
    src = Path(cfg.src).resolve()
    return Path(cfg.dst).resolve() if cfg.dst is not None else src.with_name(src.name + "_aug")


def _ranges(selected: list[int], tasks: int) -> list[list[int]]:
    """``selected`` cut into ``tasks`` contiguous ranges of as equal frame counts as whole episodes allow (by count
    of episodes: a recording's episodes are of similar length)."""
    return [selected[len(selected) * i // tasks : len(selected) * (i + 1) // tasks] for i in range(tasks)]


@dataclass
class AugmentRange:
    """The engine task of ``lcla-augment``: task ``rank`` augments its range of the selected episodes into
    ``<dst>.partial/shard-<rank>`` (``augment_dataset`` of that range, which writes it whole or not at all)."""

    cfg: AugmentConfig  # src and dst absolute
    ranges: list[list[int]]

    def __call__(self, rank: int, world_size: int) -> None:
        if world_size != len(self.ranges):
            raise ValueError(f"augment: the engine runs {world_size} tasks; this run has {len(self.ranges)} ranges")
        shard = _destination(self.cfg).with_name(_destination(self.cfg).name + ".partial") / f"shard-{rank:02d}"
        if (shard / "meta" / "info.json").is_file():  # renamed into place, then killed before its completion file
            return
        augment_dataset(
            replace(self.cfg, dst=shard, episodes=self.ranges[rank], progress=False, executor=ExecutorConfig())
        )


@dataclass
class PublishAugmented:
    """The engine's ``finish`` of ``lcla-augment``: the ranges' shards published as one dataset at ``dst``."""

    cfg: AugmentConfig
    tasks: int
    selected: list[int]
    started: float

    def __call__(self) -> Path:
        src, dst = Path(self.cfg.src), _destination(self.cfg)
        work = dst.with_name(dst.name + ".partial")
        shards = [work / f"shard-{i:02d}" for i in range(self.tasks)]
        merged = publish_shards([s for s in shards if (s / "meta" / "info.json").is_file()], work / "merged")
        for name in (schema.PROMPTS_META, schema.ROOM_META):
            payload = read_meta(src, name, required=False)
            if payload:
                write_meta(merged, name, payload)
        first = read_meta(shards[0], schema.AUGMENT_META)
        write_meta(
            merged,
            schema.AUGMENT_META,
            {
                **first,
                "source": str(src),
                "episodes": self.selected,
                "tasks": self.tasks,
                "wall_seconds": round(time.time() - self.started, 2),
            },
        )
        check_dataset(merged)
        merged.rename(dst)
        shutil.rmtree(work)
        return dst


def augment_on_engine(cfg: AugmentConfig) -> Path:
    """``augment_dataset`` as ``cfg.executor.tasks`` engine tasks of contiguous episode ranges and their publish
    (module doc). Returns ``dst`` (on Slurm: where the publishing job will write it)."""
    cfg = replace(cfg, src=Path(cfg.src).resolve(), dst=_destination(cfg))
    check_choices(cfg)
    src, dst = Path(cfg.src), Path(cfg.dst)
    work = dst.with_name(dst.name + ".partial")
    if dst.exists():
        raise FileExistsError(f"{dst}: already exists; choose another --dst or remove it")
    check_dataset(src)
    count = len(read_episodes(src))
    selected = list(cfg.episodes) if cfg.episodes is not None else list(range(count))
    bad = [e for e in selected if not 0 <= e < count]
    tasks = cfg.executor.tasks or 1
    if bad or len(selected) < tasks:
        raise DatasetError(
            f"{src}: episodes {selected} out of range, or fewer than --executor.tasks {tasks}; the "
            f"dataset has {count} episodes"
        )
    plan = json.loads(json.dumps({k: getattr(cfg, k) for k in PLAN_FIELDS} | {"tasks": tasks}, default=str))
    logs = engine_dir(cfg.executor, work, dst)
    if work.exists():
        old = read_meta(work, "plan.json", required=False) or {}
        if not cfg.resume:
            raise FileExistsError(
                f"{work}: an interrupted run is there; continue it with --resume true (same settings) or remove it"
            )
        if old != plan:
            raise ValueError(f"{work / 'plan.json'}: --resume with different settings: recorded {old}, now {plan}")
    else:
        clear_engine_dir(logs)
    write_meta(work, "plan.json", plan)
    stage = Stage(
        "augment",
        AugmentRange(cfg, _ranges(selected, tasks)),
        tasks,
        PublishAugmented(cfg, tasks, selected, time.time()),
    )
    run_stage(stage, cfg.executor, logs, "augment")
    return dst


def _augment_command(cfg: AugmentConfig) -> Path:
    engine = cfg.executor.type != "local" or (cfg.executor.tasks or 1) > 1 or cfg.executor.pin
    dst = augment_on_engine(cfg) if engine else augment_dataset(cfg)
    if dst.is_dir():
        logger.info("wrote %s", dst)
    return dst


def main(argv: list[str] | None = None) -> None:
    run_cli("augment", AugmentConfig, _augment_command, argv)


if __name__ == "__main__":
    main()
