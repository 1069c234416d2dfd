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

Several shards become one dataset with LeRobot's ``aggregate_datasets`` (``merge_shards``), which
also packs the one-file-per-episode layout. A single shard is published in place instead
(``publish_one_shard``): its data and video files stay one per episode and are never copied.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

from .dataset import DatasetError, quiet_media_logs
from .integrity import check_pointers, repair_pointers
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
        str(p.relative_to(root)) for d in COMMITTED_DIRS if (root / d).exists()
        for p in (root / d).rglob("*") if p.is_file()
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
                raise DatasetError(f"{self.root}: already exists; pass resume=True (--resume) to continue it "
                                   "or remove it")
            self.dataset = LeRobotDataset.create(
                repo_id, fps=fps, features=features, root=self.root, use_videos=True,
                rgb_encoder=encoder, metadata_buffer_size=1,
                data_files_size_in_mb=ROTATE_EVERY_EPISODE_MB, video_files_size_in_mb=ROTATE_EVERY_EPISODE_MB,
            )
            state_dir(self.root).mkdir(parents=True, exist_ok=True)
            self.progress = {"commit": -1, "episodes": 0, "frames": 0, "files": [],
                             "extra": progress["extra"] if progress else {}}  # counters of discarded episodes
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
        self.progress.update(commit=commit, episodes=self.progress["episodes"] + 1,
                             frames=self.progress["frames"] + num_frames, files=_dataset_files(self.root))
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

    from .integrity import EPISODES_DIR, META_POINTER, episodes_files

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
    info.update(data_files_size_in_mb=DEFAULT_DATA_FILE_SIZE_IN_MB,
                video_files_size_in_mb=DEFAULT_VIDEO_FILE_SIZE_IN_MB)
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
    shards = [s for s in shards if (s / "meta" / "info.json").is_file()
              and json.loads((s / "meta" / "info.json").read_text())["total_episodes"] > 0]
    if not shards:
        raise DatasetError(f"{dst}: no shard holds any episode; nothing to merge")
    try:
        aggregate_datasets([f"{repo_id}-shard{i}" for i in range(len(shards))], repo_id, roots=shards,
                           aggr_root=dst, data_files_size_in_mb=data_files_size_in_mb)
        # LeRobot packs the shards' one-per-episode episodes files but keeps their old file_index.
        repair_pointers(dst)
    except BaseException:
        shutil.rmtree(dst, ignore_errors=True)  # no partial merge left behind
        raise
    return dst
