"""A crash-safe LeRobot dataset writer: every saved episode is committed, a SIGKILL loses only the
episode being recorded, and ``resume`` rolls the shard back to its last commit and appends.

LeRobot's writer keeps its parquet files open between episodes (a parquet footer is written only on
close) and rewrites ``meta/info.json``, ``meta/stats.json`` and ``meta/tasks.parquet`` in place, so a
process killed mid-run leaves unreadable files. ``ShardWriter`` uses LeRobot's own writer with two
settings and one step added:

* tiny file-size limits (``data_files_size_in_mb`` / ``video_files_size_in_mb``) make LeRobot start a
  new data, video and episodes-meta file for every episode, so a committed file is never touched
  again (videos are never re-concatenated);
* after ``save_episode`` the writers are closed (footers written) and a commit is recorded in
  ``<shard>.state/progress.json`` (written atomically): the list of committed files and a copy of the
  three meta files LeRobot rewrites in place;
* on resume, files not in the commit are deleted and the three meta files restored, then
  ``LeRobotDataset.resume`` appends.

A single shard is published in place (``publish_one_shard``): its data and video files stay one per
episode and are never copied. Several shards are published by renaming their files into one dataset
(``publish_shards``: distinct file indices, metadata rewritten, only the later shards' data files
rewritten for their renumbered index columns). ``merge_shards`` (LeRobot's ``aggregate_datasets``)
copies them instead, leaving the shards as they are, and packs the one-file-per-episode layout.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

from .dataset import DatasetError, quiet_media_logs
from .integrity import EPISODES_DIR, META_POINTER, check_pointers, episodes_files, repair_pointers
from .video import VideoConfig, use_buffered_encoder

ROTATE_EVERY_EPISODE_MB = 1e-6  # any positive size below one episode's makes LeRobot open new files
REWRITTEN_META = ("meta/info.json", "meta/stats.json", "meta/tasks.parquet")
COMMITTED_DIRS = ("data", "meta", "videos")


def _atomic_json(path: Path, payload: dict[str, Any]) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(payload, indent=1))
    os.replace(tmp, path)


def state_dir(root: Path) -> Path:
    return root.with_name(root.name + ".state")


def read_progress(root: Path) -> dict[str, Any] | None:
    path = state_dir(root) / "progress.json"
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{path}: not valid JSON ({exc}); delete the shard to record it again") from exc


def _dataset_files(root: Path) -> list[str]:
    return sorted(
        str(p.relative_to(root))
        for d in COMMITTED_DIRS
        if (root / d).exists()
        for p in (root / d).rglob("*")
        if p.is_file()
    )


def rollback(root: Path) -> dict[str, Any] | None:
    """Bring ``root`` back to its last commit. Returns the progress record, or None (never committed:
    the shard and its state are removed)."""
    progress = read_progress(root)
    if progress is None or progress["commit"] < 0:  # no episode committed: start the shard afresh
        shutil.rmtree(root, ignore_errors=True)
        if progress is None:
            shutil.rmtree(state_dir(root), ignore_errors=True)
        return progress
    committed = set(progress["files"])
    for path in sorted(root.rglob("*"), reverse=True):  # files first, then emptied directories
        rel = str(path.relative_to(root))
        if path.is_file() and rel not in committed:
            path.unlink()
        elif path.is_dir() and not any(path.iterdir()):
            path.rmdir()
    commit = state_dir(root) / f"commit-{progress['commit']}"
    for rel in REWRITTEN_META:
        if (commit / rel).is_file():
            shutil.copy2(commit / rel, root / rel)
    return progress


class ShardWriter:
    """Record episodes into one LeRobot dataset at ``root`` with a commit after each saved episode.

    ``progress`` carries the caller's counters (``extra``) next to the committed episode and frame
    counts; they are persisted with each commit and each ``note``.
    """

    def __init__(
        self,
        root: str | Path,
        repo_id: str,
        features: dict[str, dict[str, Any]],
        fps: int,
        resume: bool = False,
        video: VideoConfig | None = None,
    ):
        quiet_media_logs()
        from lerobot.datasets import LeRobotDataset

        self.root = Path(root)
        encoder = (video or VideoConfig()).rgb_encoder()
        progress = rollback(self.root) if resume and (self.root.exists() or state_dir(self.root).exists()) else None
        if progress is not None and progress["commit"] >= 0:
            self.dataset = LeRobotDataset.resume(repo_id, root=self.root, rgb_encoder=encoder)
            self.progress = progress
        else:
            if self.root.exists():
                raise DatasetError(
                    f"{self.root}: already exists; pass resume=True (--resume) to continue it or remove it"
                )
            self.dataset = LeRobotDataset.create(
                repo_id,
                fps=fps,
                features=features,
                root=self.root,
                use_videos=True,
                rgb_encoder=encoder,
                metadata_buffer_size=1,
                data_files_size_in_mb=ROTATE_EVERY_EPISODE_MB,
                video_files_size_in_mb=ROTATE_EVERY_EPISODE_MB,
            )
            state_dir(self.root).mkdir(parents=True, exist_ok=True)
            self.progress = {
                "commit": -1,
                "episodes": 0,
                "frames": 0,
                "files": [],
                "extra": progress["extra"] if progress else {},
            }  # counters of discarded episodes
        use_buffered_encoder(self.dataset, encoder)

    @property
    def extra(self) -> dict[str, Any]:
        return self.progress["extra"]

    def add_frame(self, frame: dict[str, Any]) -> None:
        self.dataset.add_frame(frame)

    def note(self) -> None:
        """Persist ``extra`` without a new episode (e.g. after a discarded one)."""
        _atomic_json(state_dir(self.root) / "progress.json", self.progress)

    def save_episode(self, num_frames: int) -> None:
        """Save and commit the buffered episode."""
        ds = self.dataset
        buffer = ds.writer.episode_buffer
        if buffer["size"] != num_frames:
            raise RuntimeError(f"{self.root}: episode buffer holds {buffer['size']} frames, expected {num_frames}")
        ds.save_episode()
        ds.writer.close_writer()  # parquet footers now, not at the end of the run
        ds.meta._close_writer()
        commit = self.progress["commit"] + 1
        commit_dir = state_dir(self.root) / f"commit-{commit}"
        for rel in REWRITTEN_META:
            if (self.root / rel).is_file():
                (commit_dir / rel).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(self.root / rel, commit_dir / rel)
        self.progress.update(
            commit=commit,
            episodes=self.progress["episodes"] + 1,
            frames=self.progress["frames"] + num_frames,
            files=_dataset_files(self.root),
        )
        _atomic_json(state_dir(self.root) / "progress.json", self.progress)
        shutil.rmtree(state_dir(self.root) / f"commit-{commit - 1}", ignore_errors=True)

    def finalize(self) -> None:
        self.dataset.finalize()
        check_pointers(self.root)


def _fsync_write_table(table: Any, path: Path) -> None:
    import pyarrow.parquet as pq

    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as handle:
        pq.write_table(table, handle, compression="snappy")
        handle.flush()
        os.fsync(handle.fileno())


def _compact_episodes_meta(root: Path) -> None:
    """Pack ``meta/episodes`` (one file per episode in a shard) into ``chunk-000/file-000.parquet`` with
    its meta pointers set, crash-safe: the packed copy is written to ``meta/episodes.new`` and swapped in
    with two renames; a run stopped anywhere is finished (or redone) by the next call."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    live, new, old = root / EPISODES_DIR, root / (EPISODES_DIR + ".new"), root / (EPISODES_DIR + ".old")
    if old.exists():  # stopped during the swap: .new was complete before the first rename
        if not live.exists():
            new.rename(live)
        shutil.rmtree(old)
    shutil.rmtree(new, ignore_errors=True)  # stopped while writing it: redo
    files = episodes_files(root)
    if [(c, f) for _, c, f in files] == [(0, 0)]:
        return
    table = pa.concat_tables([pq.read_table(path) for path, _, _ in files], promote_options="default")
    for column in META_POINTER:
        i = table.schema.get_field_index(column)
        table = table.set_column(i, table.schema.field(i), pa.array([0] * len(table), table.schema.field(i).type))
    _fsync_write_table(table, new / "chunk-000" / "file-000.parquet")
    live.rename(old)
    new.rename(live)
    shutil.rmtree(old)


def publish_one_shard(shard: Path) -> Path:
    """Turn a finished crash-safe shard into an ordinary dataset in place, without copying a data or
    video file (the one-shard "merge"): its episodes metadata is packed into one file (pointers set),
    ``meta/info.json``'s file-size limits go back to LeRobot's defaults (a later writer, such as
    ``lerobot-edit-dataset``, packs episodes again) and every pointer is checked. Data and videos stay
    one file per episode. Every step can be stopped and redone: a second call finishes the job."""
    from lerobot.datasets.utils import DEFAULT_DATA_FILE_SIZE_IN_MB, DEFAULT_VIDEO_FILE_SIZE_IN_MB

    info_path = shard / "meta" / "info.json"
    if not info_path.is_file() or json.loads(info_path.read_text())["total_episodes"] == 0:
        raise DatasetError(f"{shard}: the shard holds no episode; nothing to publish")
    _compact_episodes_meta(shard)
    info = json.loads(info_path.read_text())
    info.update(
        data_files_size_in_mb=DEFAULT_DATA_FILE_SIZE_IN_MB, video_files_size_in_mb=DEFAULT_VIDEO_FILE_SIZE_IN_MB
    )
    _atomic_json(info_path, info)
    check_pointers(shard)
    return shard


MERGED_DATA_FILE_MB = 20  # LeRobot packs by re-reading and rewriting the growing file for every source
# file (one per episode here), so the merge costs ~(file size / episode size) x the data. Measured:
# 60 episodes (9k frames, 69 MB) merged in 19 s at 20 MB and 35 s at LeRobot's default 100 MB; a 52k
# frame recording extrapolates to ~2 min at 20 MB versus ~6 min at 100 MB.


def merge_shards(shards: list[Path], dst: Path, repo_id: str, data_files_size_in_mb: int = MERGED_DATA_FILE_MB) -> Path:
    """Merge shard datasets into ``dst`` with LeRobot's ``aggregate_datasets`` (episodes renumbered
    in shard order; files packed to ``data_files_size_in_mb`` and LeRobot's default video size), then
    set and check the ``meta/episodes`` pointer columns (``lcla_data.integrity``). ``dst`` must not
    exist; a failed merge removes it."""
    quiet_media_logs()
    from lerobot.datasets.aggregate import aggregate_datasets

    if dst.exists():
        raise DatasetError(f"{dst}: merge destination already exists")
    shards = [
        s
        for s in shards
        if (s / "meta" / "info.json").is_file()
        and json.loads((s / "meta" / "info.json").read_text())["total_episodes"] > 0
    ]
    if not shards:
        raise DatasetError(f"{dst}: no shard holds any episode; nothing to merge")
    try:
        aggregate_datasets(
            [f"{repo_id}-shard{i}" for i in range(len(shards))],
            repo_id,
            roots=shards,
            aggr_root=dst,
            data_files_size_in_mb=data_files_size_in_mb,
        )
        # LeRobot packs the shards' one-per-episode episodes files but keeps their old file_index.
        repair_pointers(dst)
    except BaseException:
        shutil.rmtree(dst, ignore_errors=True)  # no partial merge left behind
        raise
    return dst


INDEX_STATS = ("min", "max", "mean", "q01", "q10", "q50", "q90", "q99")  # the stats a constant shift moves


def _shard_tables(shard: Path) -> Any:
    """A shard's ``meta/episodes`` rows (every file, in order) as one pandas frame, and the files' schema."""
    import pandas as pd
    import pyarrow.parquet as pq

    files = [path for path, _, _ in episodes_files(shard)]
    return pd.concat([pd.read_parquet(path) for path in files], ignore_index=True), pq.read_schema(files[0])


def _plan_publish(shards: list[Path], dst: Path) -> list[dict[str, Any]]:
    """Write ``dst/meta`` for the shards published as one dataset and return the file moves that complete it.

    Shard ``s``'s episodes follow shard ``s - 1``'s: episode and frame indices are offset by the episodes
    and frames before it, its tasks are renumbered into the union of every shard's tasks (in shard order,
    as LeRobot's aggregation does), its data and video files take the next file indices (a chunk holds
    ``chunks_size`` files). The episodes rows are rewritten by LeRobot's own ``update_meta_data`` (pointers,
    ``dataset_from/to_index``, the per-episode stats of ``index``, ``episode_index``, ``task_index``) and
    packed into one episodes file; ``stats.json`` is LeRobot's ``aggregate_stats`` of the shards' with the
    shifted and renumbered columns corrected. Nothing in a shard is changed."""
    from types import SimpleNamespace

    import numpy as np
    import pandas as pd
    import pyarrow as pa
    from lerobot.datasets.aggregate import update_meta_data
    from lerobot.datasets.compute_stats import aggregate_feature_stats, aggregate_stats
    from lerobot.datasets.io_utils import load_stats, load_tasks, write_stats, write_tasks
    from lerobot.datasets.utils import (
        DEFAULT_DATA_FILE_SIZE_IN_MB,
        DEFAULT_DATA_PATH,
        DEFAULT_VIDEO_FILE_SIZE_IN_MB,
        DEFAULT_VIDEO_PATH,
    )

    infos = [json.loads((s / "meta" / "info.json").read_text()) for s in shards]
    for shard, info in zip(shards[1:], infos[1:], strict=True):
        for field in ("fps", "features", "chunks_size", "codebase_version"):
            if info[field] != infos[0][field]:
                raise DatasetError(
                    f"{shard / 'meta' / 'info.json'}: {field} differs from {shards[0]}'s; "
                    "shards of one recording share it"
                )
    chunks = infos[0]["chunks_size"]
    video_keys = [k for k, ft in infos[0]["features"].items() if ft["dtype"] == "video"]
    shard_tasks = [load_tasks(s) for s in shards]
    names = pd.concat(shard_tasks).index.unique()
    tasks = pd.DataFrame({"task_index": range(len(names))}, index=pd.Index(names, name="task"))
    done = SimpleNamespace(info=SimpleNamespace(total_episodes=0, total_frames=0), tasks=tasks)  # for update_meta_data
    next_file = dict.fromkeys(["data", *video_keys], 0)
    moves: list[dict[str, Any]] = []
    frames, stats, schema = [], [], None

    def place(
        shard: Path, path: str, key: str, chunk_index: Any, file_index: Any, rewrite: dict[str, Any]
    ) -> dict[tuple[int, int], tuple[int, int]]:
        """Give each of a shard's files of ``key`` (``data`` or a video key) the next file index."""
        mapping = {}
        for c, f in sorted({(int(c), int(f)) for c, f in zip(chunk_index, file_index, strict=True)}):
            mapping[(c, f)] = to = divmod(next_file[key], chunks)
            next_file[key] += 1
            moves.append(
                {
                    "src": str(shard / path.format(video_key=key, chunk_index=c, file_index=f)),
                    "dst": str(dst / path.format(video_key=key, chunk_index=to[0], file_index=to[1])),
                    **rewrite,
                }
            )
        return mapping

    for shard, info, src_tasks in zip(shards, infos, shard_tasks, strict=True):
        episodes, file_schema = _shard_tables(shard)
        schema = schema or file_schema
        episode_offset, index_offset = done.info.total_episodes, done.info.total_frames
        task_map = [0] * len(src_tasks)
        for task, old in src_tasks["task_index"].items():
            task_map[int(old)] = int(tasks.loc[task, "task_index"])
        renumber = {"episode_offset": episode_offset, "index_offset": index_offset, "tasks": task_map}
        if (episode_offset, index_offset) == (0, 0) and task_map == list(range(len(task_map))):
            renumber = {}  # the first shard: its data files are moved as they are
        data_map = place(
            shard, DEFAULT_DATA_PATH, "data", episodes["data/chunk_index"], episodes["data/file_index"], renumber
        )
        # video files are moved whole, never concatenated: an episode keeps its span in its file
        videos = {
            key: {
                "chunk": 0,
                "file": 0,
                "latest_duration": 0,
                "episode_duration": 0,
                "src_to_offset": {},
                "src_to_dst": place(
                    shard,
                    DEFAULT_VIDEO_PATH,
                    key,
                    episodes[f"videos/{key}/chunk_index"],
                    episodes[f"videos/{key}/file_index"],
                    {},
                ),
            }
            for key in video_keys
        }
        episodes = update_meta_data(
            episodes, done, {"chunk": 0, "file": 0}, {"chunk": 0, "file": 0, "src_to_dst": data_map}, videos
        )
        frames.append(episodes)
        shard_stats = load_stats(shard) or {}
        for name, offset in (("episode_index", episode_offset), ("index", index_offset)):
            for stat in INDEX_STATS:
                if stat in shard_stats.get(name, {}):
                    shard_stats[name][stat] = shard_stats[name][stat] + offset
        stats.append(shard_stats)
        done.info.total_episodes += info["total_episodes"]
        done.info.total_frames += info["total_frames"]

    episodes = pd.concat(frames, ignore_index=True)
    episodes["meta/episodes/chunk_index"] = 0  # one packed episodes file
    episodes["meta/episodes/file_index"] = 0
    total_stats = aggregate_stats(stats)
    task_columns = [c for c in episodes.columns if c.startswith("stats/task_index/")]
    if "task_index" in total_stats and task_columns:  # renumbered, not shifted: from the episodes' corrected stats
        total_stats["task_index"] = aggregate_feature_stats(
            [{c.rsplit("/", 1)[1]: np.asarray(row[c]) for c in task_columns} for _, row in episodes.iterrows()]
        )
    _fsync_write_table(
        pa.Table.from_pandas(episodes, schema=schema, preserve_index=False),
        dst / "meta" / "episodes" / "chunk-000" / "file-000.parquet",
    )
    write_tasks(tasks, dst)
    write_stats(total_stats, dst)
    info = {
        **infos[0],
        "total_episodes": done.info.total_episodes,
        "total_frames": done.info.total_frames,
        "total_tasks": len(tasks),
        "splits": {"train": f"0:{done.info.total_episodes}"},
        "data_files_size_in_mb": DEFAULT_DATA_FILE_SIZE_IN_MB,
        "video_files_size_in_mb": DEFAULT_VIDEO_FILE_SIZE_IN_MB,
    }
    _atomic_json(dst / "meta" / "info.json", info)
    return moves


def _apply_move(move: dict[str, Any]) -> None:
    """Put one shard file at its place in the published dataset (a rename; a data file of a later shard is
    rewritten with its ``index``, ``episode_index`` and ``task_index`` renumbered). Done again after a stop
    anywhere, it finishes the job: the destination only ever appears complete."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq
    from lerobot.datasets.io_utils import write_table_one_row_group_per_episode

    src, dst = Path(move["src"]), Path(move["dst"])
    if dst.exists():
        if "tasks" in move:  # rewritten, then stopped before the source was removed
            src.unlink(missing_ok=True)
        return
    if not src.exists():
        raise DatasetError(f"{src}: missing, and its destination {dst} too; the shard was changed during publishing")
    dst.parent.mkdir(parents=True, exist_ok=True)
    if "tasks" not in move:
        os.rename(src, dst)
        return
    table = pq.read_table(src)
    for name, new in (
        ("episode_index", lambda col: pc.add(col, pa.scalar(move["episode_offset"], col.type))),
        ("index", lambda col: pc.add(col, pa.scalar(move["index_offset"], col.type))),
        ("task_index", lambda col: pa.array(np.asarray(move["tasks"])[col.to_numpy()], col.type)),
    ):
        i = table.schema.get_field_index(name)
        table = table.set_column(i, table.schema.field(i), new(table.column(i).combine_chunks()))
    tmp = dst.with_name(dst.name + ".tmp")
    write_table_one_row_group_per_episode(table, tmp)
    with open(tmp, "rb") as handle:
        os.fsync(handle.fileno())
    os.replace(tmp, dst)
    src.unlink()


def publish_shards(shards: list[Path], dst: Path) -> Path:
    """Publish finished crash-safe shards as one dataset at ``dst`` by renaming their data and video files
    into place (distinct file indices in ``chunk-CCC/file-FFF``) instead of LeRobot's aggregation, which
    copies and re-packs every file (``merge_shards``). The metadata is rewritten (``_plan_publish``); of
    the data, only the files of shards after the first are rewritten, for their ``index``,
    ``episode_index`` and ``task_index`` columns. Files stay one per episode, as ``publish_one_shard``
    leaves them.

    Crash-safe and resumable: the metadata is written into ``dst`` first, then the list of moves is
    recorded in ``<dst>.publish.json`` (atomic rename); only then are files moved out of the shards. A call
    after a stop before that record starts again from the untouched shards; after it, it finishes the
    moves. The shards' emptied directories are left for the caller to remove."""
    quiet_media_logs()
    plan_path = dst.with_name(dst.name + ".publish.json")
    if plan_path.is_file():
        moves = json.loads(plan_path.read_text())["moves"]
    else:
        shards = [
            s
            for s in shards
            if (s / "meta" / "info.json").is_file()
            and json.loads((s / "meta" / "info.json").read_text())["total_episodes"] > 0
        ]
        if not shards:
            raise DatasetError(f"{dst}: no shard holds any episode; nothing to publish")
        shutil.rmtree(dst, ignore_errors=True)  # a plan stopped half-written is redone
        moves = _plan_publish(shards, dst)
        _atomic_json(plan_path, {"shards": [str(s) for s in shards], "moves": moves})
    for move in moves:
        _apply_move(move)
    check_pointers(dst)
    return dst
