"""Opening and checking lcla datasets on local disk, and the lcla meta files.

``open_dataset`` is the one way lcla commands read a dataset: it checks the root before LeRobot sees
it (plain ``LeRobotDataset`` falls back to the Hugging Face Hub when a local file is missing; ours
never does), names the file and what is wrong on any problem, and returns a ``LeRobotDataset``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from . import schema
from .files import read_json
from .info import DatasetError, read_info
from .integrity import check_pointers


def quiet_media_logs() -> None:
    """Silence FFmpeg's per-file encoder banners and ``datasets``' per-episode progress bars.

    LeRobot's video helpers call ``av.logging.restore_default_callback()`` after they encode, which
    puts FFmpeg's own stderr logger (level INFO) back, so call this again before each encode."""
    # torchcodec (LeRobot's decoder) links FFmpeg itself and reads its log level from the environment.
    os.environ.setdefault("TORCHCODEC_FFMPEG_LOG_LEVEL", "ERROR")
    import av
    import datasets

    av.logging.set_level(av.logging.ERROR)
    if hasattr(av.logging, "set_libav_level"):  # PyAV >= 14: FFmpeg's own threshold, kept by its default logger
        av.logging.set_libav_level(av.logging.ERROR)
    datasets.disable_progress_bars()


def _offline() -> None:
    # A local root must never reach the Hub: make huggingface_hub refuse before lerobot is imported.
    os.environ.setdefault("HF_HUB_OFFLINE", "1")


def require_features(root: Path, info: dict[str, Any], keys: tuple[str, ...] | list[str]) -> None:
    """Raise naming ``meta/info.json`` and every missing feature key."""
    missing = [k for k in keys if k not in info["features"]]
    if missing:
        raise DatasetError(
            f"{Path(root) / 'meta' / 'info.json'}: missing feature(s) {missing}; this command needs {list(keys)}"
        )


def check_latent_widths(root: Path, info: dict[str, Any], widths: tuple[int, ...] = schema.LATENT_DIMS) -> None:
    """Every stored latent has the width its key says (and the expert's taps)."""
    for dim in widths:
        key = schema.latent_key(dim)
        ft = info["features"].get(key)
        if ft is None:
            raise DatasetError(f"{Path(root) / 'meta' / 'info.json'}: missing feature {key!r}")
        if list(ft["shape"]) != [dim]:
            raise DatasetError(
                f"{Path(root) / 'meta' / 'info.json'}: feature {key!r} has shape {list(ft['shape'])}, "
                f"expected [{dim}] (the expert's latent width)"
            )


def check_files(root: Path, info: dict[str, Any]) -> None:
    """Every data parquet is readable and their rows add up to ``total_frames``, and every video listed in the
    episodes meta exists and decodes."""
    import pyarrow.parquet as pq

    root = Path(root)
    episodes_dir = root / "meta" / "episodes"
    data_files = sorted((root / "data").glob("chunk-*/file-*.parquet"))
    if info["total_frames"] > 0 and not data_files:
        raise DatasetError(
            f"{root / 'data'}: no data parquet files, but meta/info.json lists {info['total_frames']} frames"
        )
    meta_files = sorted(episodes_dir.glob("chunk-*/file-*.parquet"))
    if info["total_episodes"] > 0 and not meta_files:
        raise DatasetError(
            f"{episodes_dir}: no episodes parquet files, but meta/info.json lists {info['total_episodes']} episodes"
        )
    rows = 0
    for path in [*data_files, *meta_files, root / "meta" / "tasks.parquet"]:
        try:
            parquet = pq.ParquetFile(path)
        except Exception as exc:  # pyarrow raises several types for truncated or foreign files
            raise DatasetError(f"{path}: not a readable parquet file ({type(exc).__name__}: {exc})") from exc
        rows += parquet.metadata.num_rows if path in data_files else 0
    if rows != info["total_frames"]:
        raise DatasetError(
            f"{root / 'data'}: the data files hold {rows} rows, but meta/info.json lists {info['total_frames']} frames"
        )
    video_keys = [k for k, ft in info["features"].items() if ft["dtype"] == "video"]
    if not video_keys or not meta_files:
        return
    import av

    episodes = read_episodes(root)
    for key in video_keys:
        expected: dict[Path, int] = {}
        for ep in episodes:
            path = video_file(root, info, ep, key)
            expected[path] = expected.get(path, 0) + int(ep["length"])
        for path, frames in expected.items():
            if not path.is_file():
                raise DatasetError(f"{path}: missing video file of feature {key!r} (listed in {episodes_dir})")
            try:  # demuxing reads every packet without decoding: catches truncated files cheaply
                with av.open(str(path)) as container:
                    if not container.streams.video:
                        raise DatasetError(f"{path}: holds no video stream")
                    packets = sum(1 for p in container.demux(container.streams.video[0]) if p.size > 0)
            except DatasetError:
                raise
            except Exception as exc:
                raise DatasetError(f"{path}: not a readable video file ({type(exc).__name__}: {exc})") from exc
            if packets != frames:
                raise DatasetError(
                    f"{path}: holds {packets} video frames, expected {frames} (the episodes "
                    f"meta lists {frames} frames of {key!r} in this file); truncated or corrupt"
                )


# ------------------------------------------------------------------------ reading without LeRobot
# pyarrow only: ``lcla-browse`` and the demo start in about a second instead of importing LeRobot.
def read_episodes(root: str | Path) -> list[dict[str, Any]]:
    """The rows of ``meta/episodes`` (one dict per episode), ordered by ``episode_index``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    files = sorted((Path(root) / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    if not files:
        return []
    rows = pa.concat_tables([pq.read_table(f) for f in files], promote_options="default").to_pylist()
    return sorted(rows, key=lambda r: r["episode_index"])


def read_tasks(root: str | Path) -> dict[int, str]:
    """``task_index -> task`` (the prompt) from ``meta/tasks.parquet``."""
    import pyarrow.parquet as pq

    table = pq.read_table(Path(root) / "meta" / "tasks.parquet").to_pandas()
    return {int(i): str(t) for t, i in zip(table.index, table["task_index"], strict=True)}


def read_frames(root: str | Path, columns: list[str], start: int = 0, stop: int | None = None) -> dict[str, Any]:
    """Per-frame columns (``(N, ...)`` numpy arrays) of the frames with ``start <= index < stop``, in index order."""
    import numpy as np
    import pyarrow.compute as pc
    import pyarrow.dataset as pads

    files = sorted(str(p) for p in (Path(root) / "data").glob("chunk-*/file-*.parquet"))
    if not files:
        raise DatasetError(f"{Path(root) / 'data'}: no data parquet files")
    wanted = list(dict.fromkeys(["index", *columns]))
    where = pc.field("index") >= start
    if stop is not None:
        where = where & (pc.field("index") < stop)
    table = pads.dataset(files, format="parquet").to_table(columns=wanted, filter=where).sort_by("index")
    return {
        c: np.stack(table.column(c).to_numpy(zero_copy_only=False)) if len(table) else np.empty((0,)) for c in wanted
    }


def video_file(root: str | Path, info: dict[str, Any], episode: dict[str, Any], key: str) -> Path:
    """The video file holding camera ``key`` of ``episode`` (a row of ``read_episodes``)."""
    return Path(root) / info["video_path"].format(
        video_key=key, chunk_index=episode[f"videos/{key}/chunk_index"], file_index=episode[f"videos/{key}/file_index"]
    )


def open_dataset(
    root: str | Path,
    require: tuple[str, ...] | list[str] = (),
    episodes: list[int] | None = None,
    latent_dims: tuple[int, ...] | None = None,
    **kwargs: Any,
):
    """A read-only ``LeRobotDataset`` of the local dataset at ``root``, checked first (never the Hub).

    ``require``: feature keys the caller needs; ``latent_dims``: latent widths the caller's expert has
    (each must be stored with that width).
    """
    _offline()
    root = Path(root)
    info = read_info(root)
    require_features(root, info, require)
    if latent_dims is not None:
        check_latent_widths(root, info, latent_dims)
    _check_files_and_pointers(root, info)
    quiet_media_logs()
    from lerobot.datasets import LeRobotDataset

    repo_id = _repo_id(root)
    if episodes is not None:
        bad = [e for e in episodes if not 0 <= e < info["total_episodes"]]
        if bad:
            raise DatasetError(
                f"{root}: episode(s) {bad} out of range; the dataset has "
                f"{info['total_episodes']} episodes (0..{info['total_episodes'] - 1})"
            )
    try:
        return LeRobotDataset(repo_id, root=root, episodes=episodes, **kwargs)
    except Exception as exc:
        raise DatasetError(f"{root}: LeRobot could not load the dataset ({type(exc).__name__}: {exc})") from exc


def _repo_id(root: Path) -> str:
    return read_meta(root, schema.ROOM_META, required=False).get("repo_id", f"local/{root.name}")


def _check_files_and_pointers(root: Path, info: dict[str, Any]) -> None:
    check_files(root, info)
    check_pointers(root)  # LeRobot's loader ignores a wrong meta/episodes pointer; its edit tools do not


def check_dataset(root: str | Path) -> None:
    """Everything ``open_dataset`` checks before it loads, then LeRobot's metadata loader and, for every
    data file, LeRobot's cast of its first row to the features: the check lcla runs before publishing
    a write. Unlike ``open_dataset`` it does not build LeRobot's frame cache (``datasets`` converts every
    data file to Arrow, keyed by the file's path, so a cache built before the final rename is wasted)."""
    _offline()
    root = Path(root)
    info = read_info(root)
    _check_files_and_pointers(root, info)
    quiet_media_logs()
    import pyarrow.parquet as pq
    from datasets.table import cast_table_to_features
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
    from lerobot.datasets.feature_utils import get_hf_features_from_features

    try:
        meta = LeRobotDatasetMetadata(_repo_id(root), root=root)
    except Exception as exc:
        raise DatasetError(f"{root}: LeRobot could not load the metadata ({type(exc).__name__}: {exc})") from exc
    features = get_hf_features_from_features(meta.features)
    for path in sorted((root / "data").glob("chunk-*/file-*.parquet")):
        try:
            cast_table_to_features(pq.ParquetFile(path).read_row_group(0).slice(0, 1), features)
        except Exception as exc:
            raise DatasetError(
                f"{path}: does not match the features of meta/info.json ({type(exc).__name__}: {exc})"
            ) from exc


def read_meta(root: str | Path, name: str, required: bool = True) -> dict[str, Any]:
    """One lcla meta file (``schema.PROMPTS_META``, ``schema.ROOM_META``, ...) as a dict."""
    path = Path(root) / name
    if not path.is_file():
        if required:
            raise DatasetError(f"{path}: missing; is {root} an lcla dataset (written by lcla-record)?")
        return {}
    return read_json(path, f"lcla dataset's {name} (written by lcla-record)", DatasetError)


def check_dataset_expert(root: str | Path, weights_hash: str, what: str = "the expert loaded") -> None:
    """Refuse to use a dataset's recorded latents with an expert other than the one that recorded them: its
    ``meta/lcla_room.json`` field ``expert.weights_hash`` (``FrozenExpert.weights_hash``) must equal
    ``weights_hash``. Datasets recorded before the field existed are let through (nothing to compare)."""
    recorded = read_meta(root, schema.ROOM_META, required=False).get("expert", {}).get("weights_hash", "")
    if recorded and recorded != weights_hash:
        raise DatasetError(
            f"{Path(root) / schema.ROOM_META}: field 'expert.weights_hash' is {recorded[:16]}..., but {what} has "
            f"{weights_hash[:16]}...; its latents are another expert's: load the expert the dataset names "
            "(expert.source) or record the dataset again"
        )


def write_meta(root: str | Path, name: str, payload: dict[str, Any]) -> Path:
    """Write a meta file atomically (temp file + rename)."""
    path = Path(root) / name
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(payload, indent=1))
    os.replace(tmp, path)
    return path


def prompt_set(root: str | Path) -> dict[str, Any]:
    """The room's prompt set stored with the dataset: ``{"room", "goals": {goal: {"label", "prompts"}}}``."""
    return read_meta(root, schema.PROMPTS_META)


def all_prompts(prompts: dict[str, Any]) -> set[str]:
    return {p["text"] for goal in prompts["goals"].values() for p in goal["prompts"]}
