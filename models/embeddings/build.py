"""Writing an embedding cache's arrays: a dataset's frames decoded span by span in one thread while the backbone
encodes the previous span's batches, each batch's rows flushed before the header counts them (so a killed build
resumes at the last row on disk), and a new cache seeded from a prefix cache (an aggregate's first episodes).
``EmbeddingCache.build_or_open`` (``cache.py``) decides what to build; this module writes it.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from .cache_format import ARRAYS, HEADER, open_array, read_header, write_json

logger = logging.getLogger(__name__)

PREFIX_TOLERANCE = 2e-2  # |cached - recomputed| allowed on the checked rows of a prefix (fp16 storage: ~1e-3)
SPAN = 256  # frames decoded at once (one episode, or a piece of a long one)


def encode_frames(
    dataset: Any, directory: Path, header: dict[str, Any], backbone: Any, batch_size: int, progress: bool
) -> None:
    """Encode ``dataset``'s frames from ``header["frames_done"]`` on into ``directory``'s arrays, ``batch_size`` per
    backbone call, and count each batch in the header once its rows are on disk."""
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
    spans = frame_spans(dataset, header["frames_done"])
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
        pending = decoder.submit(decode_span, dataset, header["camera_key"], spans[0]) if spans else None
        queued, first = None, header["frames_done"]  # decoded frames not yet encoded, from global row first
        try:
            for k in range(len(spans)):
                frames = pending.result()
                pending = (
                    decoder.submit(decode_span, dataset, header["camera_key"], spans[k + 1])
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


def seed_from_prefix(dataset: Any, directory: Path, header: dict[str, Any], prefix: Path, backbone: Any) -> None:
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
                    decode_span(dataset, header["camera_key"], (row, row + 1))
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


def frame_spans(dataset: Any, done: int) -> list[tuple[int, int]]:
    """[first, stop) global frame ranges from ``done`` on, within one episode and at most ``SPAN`` long."""
    spans = []
    for ep in range(dataset.meta.total_episodes):
        meta = dataset.meta.episodes[ep]
        start, stop = max(int(meta["dataset_from_index"]), done), int(meta["dataset_to_index"])
        spans += [(first, min(first + SPAN, stop)) for first in range(start, stop, SPAN)]
    return spans


def decode_span(dataset: Any, camera_key: str, span: tuple[int, int]) -> Any:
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
