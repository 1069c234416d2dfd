"""The pointer columns of a LeRobot v3.0 dataset's ``meta/episodes``: checked and repaired (CLI: ``dataset_cli.py``).

Each row of ``meta/episodes/chunk-CCC/file-FFF.parquet`` describes one episode and points at files:

* ``meta/episodes/chunk_index`` / ``file_index``: the episodes file that holds the row itself. LeRobot's
  loader ignores it; its edit tools (``lerobot-edit-dataset`` delete, split, merge) open that file
  to read the episode's stats, so a wrong value ends them in ``FileNotFoundError``;
* ``data/chunk_index`` / ``file_index``: the data parquet holding the episode's frames;
* ``videos/<key>/chunk_index`` / ``file_index`` (+ ``from_timestamp`` / ``to_timestamp``): the video
  file of each camera and the episode's span in it.

``check_pointers`` verifies every pointer resolves to an existing file and the frame ranges agree
(episodes numbered 0..N-1 in file order; ``dataset_from_index`` / ``dataset_to_index`` contiguous and
``length`` long; the data file holds exactly those ``index`` values; video spans ``length / fps`` long
and non-overlapping). lcla runs it after every write (``merge_shards``, ``lcla-record``,
``lcla-augment``, through ``open_dataset``).

``repair_pointers`` rewrites the meta and data pointers from the files themselves: the row's own
episodes file and the data file whose ``episode_index`` column holds the episode. Video pointers
cannot be recovered from the videos and are only checked. Every rewritten episodes file is written
to a temporary file next to it, fsynced, and renamed over the original once all are written: a
failure before the renames leaves every original untouched; each renamed file is complete, so a run
stopped between renames leaves a readable dataset that a second ``repair`` finishes.

Why LeRobot writes wrong meta pointers: ``lerobot.datasets.aggregate`` (``aggregate_datasets``, used by
``merge_shards`` and ``lerobot-edit-dataset merge``) packs a source's episodes files into one but only
offsets each row's old ``file_index``, so a source with several episodes files (our crash-safe
shards write one per episode) comes out pointing at files that do not exist. ``merge_shards`` runs
``repair_pointers`` on its output.

Usage::

    lcla-dataset check --root outputs/datasets/room_a_expert
    lcla-dataset repair --root outputs/datasets/room_a_expert
"""

from __future__ import annotations

import logging
import os
import re
from pathlib import Path
from typing import Any

from .info import DatasetError, read_info

logger = logging.getLogger(__name__)

EPISODES_DIR = "meta/episodes"
META_POINTER = ("meta/episodes/chunk_index", "meta/episodes/file_index")
DATA_POINTER = ("data/chunk_index", "data/file_index")
_FILE_NAME = re.compile(r"chunk-(\d+)/file-(\d+)\.parquet$")
TIMESTAMP_TOLERANCE_S = 1e-3  # video spans are stored as float seconds computed from frame counts


def _video_pointer(key: str) -> tuple[str, str]:
    return f"videos/{key}/chunk_index", f"videos/{key}/file_index"


def episodes_files(root: Path) -> list[tuple[Path, int, int]]:
    """``(path, chunk_index, file_index)`` of every episodes parquet, in (chunk, file) order."""
    out = []
    for path in (Path(root) / EPISODES_DIR).glob("chunk-*/file-*.parquet"):
        match = _FILE_NAME.search(path.as_posix())
        if match:
            out.append((path, int(match.group(1)), int(match.group(2))))
    return sorted(out, key=lambda x: (x[1], x[2]))


def _read_episodes(root: Path) -> list[dict[str, Any]]:
    """Every episodes row without its stats, with ``_file`` (the episodes file it is in) added."""
    import pyarrow.parquet as pq

    rows = []
    for path, chunk, file in episodes_files(root):
        columns = [c for c in pq.read_schema(path).names if not c.startswith("stats/")]
        for row in pq.read_table(path, columns=columns).to_pylist():
            rows.append({**row, "_file": (path, chunk, file)})
    return rows


def _data_episodes(root: Path) -> dict[Path, dict[int, tuple[int, int, int]]]:
    """Data file -> episode -> (rows, first index, last index), read from the files' own columns."""
    import pyarrow.parquet as pq

    out: dict[Path, dict[int, tuple[int, int, int]]] = {}
    for path in sorted((Path(root) / "data").glob("chunk-*/file-*.parquet")):
        table = pq.read_table(path, columns=["episode_index", "index"])
        grouped = table.group_by("episode_index").aggregate([("index", "count"), ("index", "min"), ("index", "max")])
        out[path] = {
            int(e): (int(n), int(lo), int(hi))
            for e, n, lo, hi in zip(
                grouped["episode_index"].to_pylist(),
                grouped["index_count"].to_pylist(),
                grouped["index_min"].to_pylist(),
                grouped["index_max"].to_pylist(),
                strict=True,
            )
        }
    return out


def pointer_problems(root: str | Path) -> list[str]:
    """Every inconsistency between ``meta/episodes`` and the files it points at (empty: consistent).

    Each problem is one line naming the file, the episode, the column, what was found and what was
    expected."""
    root = Path(root)
    info = read_info(root)
    rows = _read_episodes(root)
    problems: list[str] = []
    if len(rows) != info["total_episodes"]:
        problems.append(
            f"{root / EPISODES_DIR}: holds {len(rows)} episode rows, expected "
            f"{info['total_episodes']} (meta/info.json total_episodes)"
        )
    frames = 0
    data = _data_episodes(root)
    video_keys = [k for k, ft in info["features"].items() if ft["dtype"] == "video"]
    spans: dict[Path, list[tuple[float, float, int]]] = {}
    for position, row in enumerate(rows):
        path, chunk, file = row["_file"]
        ep = row["episode_index"]
        where = f"{path}: episode {ep}"
        if ep != position:
            problems.append(f"{where}: row {position} in file order has episode_index {ep}, expected {position}")
        if (row.get(META_POINTER[0]), row.get(META_POINTER[1])) != (chunk, file):
            problems.append(
                f"{where}: columns {list(META_POINTER)} are "
                f"{[row.get(META_POINTER[0]), row.get(META_POINTER[1])]}, expected [{chunk}, {file}] "
                "(the file holding the row)"
            )
        start, stop, length = row["dataset_from_index"], row["dataset_to_index"], row["length"]
        if start != frames or stop - start != length:
            problems.append(
                f"{where}: dataset_from_index..dataset_to_index is {start}..{stop} with length "
                f"{length}, expected {frames}..{frames + length}"
            )
        frames += length
        data_path = root / info["data_path"].format(chunk_index=row[DATA_POINTER[0]], file_index=row[DATA_POINTER[1]])
        if not data_path.is_file():
            problems.append(
                f"{where}: columns {list(DATA_POINTER)} = {[row[c] for c in DATA_POINTER]} point at "
                f"{data_path}, which does not exist"
            )
        elif (held := data.get(data_path, {}).get(ep)) != (length, start, stop - 1):
            problems.append(
                f"{where}: {data_path} holds (rows, first index, last index) = {held} of this "
                f"episode, expected ({length}, {start}, {stop - 1})"
            )
        for key in video_keys:
            columns = _video_pointer(key)
            video = root / info["video_path"].format(
                video_key=key, chunk_index=row[columns[0]], file_index=row[columns[1]]
            )
            if not video.is_file():
                problems.append(
                    f"{where}: columns {list(columns)} = {[row[c] for c in columns]} point at {video}, "
                    "which does not exist"
                )
                continue
            t0, t1 = row[f"videos/{key}/from_timestamp"], row[f"videos/{key}/to_timestamp"]
            if abs((t1 - t0) - length / info["fps"]) > 1.0 / info["fps"] + TIMESTAMP_TOLERANCE_S:
                problems.append(
                    f"{where}: {key} spans {t0:.4f}..{t1:.4f} s in {video}, expected "
                    f"{length / info['fps']:.4f} s ({length} frames at {info['fps']} fps)"
                )
            spans.setdefault(video, []).append((t0, t1, ep))
    if frames != info["total_frames"]:
        problems.append(
            f"{root / EPISODES_DIR}: episode lengths sum to {frames}, expected {info['total_frames']} "
            "(meta/info.json total_frames)"
        )
    for video, episodes in spans.items():
        episodes.sort()
        for (_, end, a), (begin, _, b) in zip(episodes, episodes[1:], strict=False):
            if begin < end - TIMESTAMP_TOLERANCE_S:
                problems.append(
                    f"{video}: episodes {a} and {b} overlap (episode {a} ends at {end:.4f} s, "
                    f"episode {b} starts at {begin:.4f} s)"
                )
    return problems


def check_pointers(root: str | Path) -> None:
    """Raise ``DatasetError`` (one line: the first problem and how many more) unless every pointer resolves."""
    problems = pointer_problems(root)
    if problems:
        more = f" (and {len(problems) - 1} more problem(s))" if len(problems) > 1 else ""
        raise DatasetError(f"{problems[0]}{more}; run `lcla-dataset repair --root {root}`")


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def repair_pointers(root: str | Path) -> int:
    """Rewrite the meta and data pointer columns of ``meta/episodes`` from the files themselves, atomically;
    then check every pointer. Returns the number of episodes files rewritten (0: already right)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    root = Path(root)
    read_info(root)  # a usable dataset root, or a one-line error naming what is wrong
    holder: dict[int, tuple[int, int]] = {}  # episode -> (chunk, file) of the data file holding it
    for path, episodes in _data_episodes(root).items():
        match = _FILE_NAME.search(path.as_posix())
        holder.update({ep: (int(match.group(1)), int(match.group(2))) for ep in episodes})
    pending: list[tuple[Path, Path]] = []
    try:
        for path, chunk, file in episodes_files(root):
            table = pq.read_table(path)
            episodes = table.column("episode_index").to_pylist()
            missing = [e for e in episodes if e not in holder]
            if missing:
                raise DatasetError(f"{path}: episode(s) {missing[:5]} are in no data file under {root / 'data'}")
            wanted = {
                META_POINTER[0]: [chunk] * len(episodes),
                META_POINTER[1]: [file] * len(episodes),
                DATA_POINTER[0]: [holder[e][0] for e in episodes],
                DATA_POINTER[1]: [holder[e][1] for e in episodes],
            }
            if all(table.column(c).to_pylist() == v for c, v in wanted.items()):
                continue
            for column, values in wanted.items():
                i = table.schema.get_field_index(column)
                table = table.set_column(i, table.schema.field(i), pa.array(values, table.schema.field(i).type))
            tmp = path.with_name(path.name + ".repair-tmp")
            pending.append((tmp, path))
            with open(tmp, "wb") as handle:
                pq.write_table(table, handle, compression="snappy")
                handle.flush()
                os.fsync(handle.fileno())
    except BaseException:
        for tmp, _ in pending:
            tmp.unlink(missing_ok=True)
        raise
    for tmp, path in pending:
        os.replace(tmp, path)
        _fsync_dir(path.parent)
        logger.info("%s: rewrote the meta and data pointer columns", path)
    check_pointers(root)
    return len(pending)
