"""A video encoder for LeRobot's ``DatasetWriter`` that keeps an episode's frames in memory and
encodes them when the episode is saved.

LeRobot's ``StreamingVideoEncoder`` encodes in a background thread and computes running image
statistics on every frame; on a 2-core CPU that thread falls behind the simulator, and when its
queue is full it *drops frames* (a dataset whose video is shorter than its parquet rows). This class
has the same interface (``start_episode``, ``feed_frame``, ``finish_episode``, ``cancel_episode``,
``close``), never drops a frame, encodes with PyAV straight from the numpy frames (no PIL round
trip) with the codec options LeRobot would use, and computes the image statistics LeRobot stores on a
subsample of the episode's frames, as LeRobot's own ``compute_episode_stats`` does for image paths
(from exact 256-level histograms, ``image_stats``, rather than LeRobot's running estimate).

``decode_frames`` reads an episode's frames back from a video file (``lcla-augment``, ``lcla-browse``).
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any, Literal

import numpy as np

from .dataset import DatasetError, quiet_media_logs

STATS_FRAMES = 16  # frames per episode used for the image statistics (LeRobot samples a few dozen)


Codec = Literal["h264", "hevc", "libsvtav1"]


@dataclass
class VideoConfig:
    """How an lcla command encodes video (``--video.vcodec``, ``--video.crf``, ...): the one place the
    codec defaults live. H.264 ultrafast keeps up with the simulator on a 2-core CPU."""

    vcodec: Codec = "h264"  # codec (LeRobot's default is libsvtav1)
    crf: int = 23  # quality: lower is better and larger
    gop: int = 10  # keyframe interval: random access decodes at most this many frames
    preset: str | None = "ultrafast"  # encoder speed preset (codec-specific; None: the codec's default)

    def rgb_encoder(self) -> Any:
        """LeRobot's ``RGBEncoderConfig`` with these settings (imports lerobot)."""
        from lerobot.configs.video import RGBEncoderConfig

        return RGBEncoderConfig(vcodec=self.vcodec, crf=self.crf, g=self.gop, preset=self.preset)


def add_video_stream(container: Any, rgb_encoder: Any, fps: int, size: tuple[int, int], threads: int | None) -> Any:
    """A PyAV video stream in ``container`` with LeRobot's codec options for ``rgb_encoder``
    (``RGBEncoderConfig``); ``size`` is (height, width)."""
    quiet_media_logs()
    options = rgb_encoder.get_codec_options(threads, as_strings=True)
    stream = container.add_stream(rgb_encoder.vcodec, fps, options=options)
    stream.pix_fmt = rgb_encoder.pix_fmt
    stream.height, stream.width = size
    stream.time_base = Fraction(1, fps)
    return stream


def encode_frames(container: Any, stream: Any, frames: Any, first_pts: int, fps: int) -> None:
    """Encode and mux (H, W, 3) uint8 ``frames`` with consecutive timestamps from ``first_pts``."""
    import av

    for i, image in enumerate(frames):
        frame = av.VideoFrame.from_ndarray(image, format="rgb24")
        frame.pts, frame.time_base = first_pts + i, Fraction(1, fps)
        for packet in stream.encode(frame):
            container.mux(packet)


QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)  # LeRobot's DEFAULT_QUANTILES, stored as q01 .. q99


def image_stats(frames: list[np.ndarray]) -> dict[str, np.ndarray]:
    """The per-channel statistics LeRobot stores for a camera (``min``, ``max``, ``mean``, ``std``,
    ``count``, ``q01`` .. ``q99``, in 0-255) of uint8 (H, W, C) frames, from their exact 256-level
    histograms. LeRobot's ``RunningQuantileStats`` estimates the same numbers with 5,000-bin running
    histograms (its quantiles come out within a fraction of a level of these, its std within 0.1%),
    in about four times the time (0.1 s per 16-frame 224x224 sample here)."""
    pixels = np.stack(frames).reshape(-1, frames[0].shape[-1])
    levels = np.arange(256, dtype=np.float64)
    hist = np.stack([np.bincount(pixels[:, c], minlength=256) for c in range(pixels.shape[1])]).astype(np.float64)
    count = hist[0].sum()
    mean = hist @ levels / count
    std = np.sqrt(np.maximum(0.0, hist @ levels**2 / count - mean**2))
    cumulative = np.cumsum(hist, axis=1)
    present = hist > 0
    stats = {
        "min": present.argmax(1).astype(np.float64),
        "max": 255.0 - present[:, ::-1].argmax(1),
        "mean": mean,
        "std": std,
        "count": np.array([int(count)]),
    }
    for q in QUANTILES:
        stats[f"q{round(q * 100):02d}"] = np.array([float(np.searchsorted(c, q * count)) for c in cumulative])
    return stats


class BufferedVideoEncoder:
    def __init__(self, fps: int, rgb_encoder: Any, encoder_threads: int | None = None):
        self.fps = fps
        self.encoder = rgb_encoder
        self.encoder_threads = encoder_threads
        self._frames: dict[str, list[np.ndarray]] = {}
        self._temp_dir: Path | None = None
        self._episode_active = False

    def start_episode(self, video_keys: list[str], temp_dir: Path, depth_video_keys: list[str] | None = None) -> None:
        if depth_video_keys:
            raise ValueError(f"BufferedVideoEncoder: depth videos are not supported (found {depth_video_keys})")
        self._frames = {key: [] for key in video_keys}
        self._temp_dir = Path(temp_dir)
        self._episode_active = True

    def feed_frame(self, video_key: str, image: np.ndarray) -> None:
        if not self._episode_active:
            raise RuntimeError("No active episode. Call start_episode() first.")
        image = np.asarray(image)
        if image.ndim == 3 and image.shape[0] in (1, 3) and image.shape[-1] not in (1, 3):
            image = image.transpose(1, 2, 0)
        if image.dtype != np.uint8:
            image = (image * 255).astype(np.uint8)
        self._frames[video_key].append(np.ascontiguousarray(image))

    def _encode(self, frames: list[np.ndarray], path: Path) -> None:
        import av

        with av.open(str(path), "w") as container:
            stream = add_video_stream(container, self.encoder, self.fps, frames[0].shape[:2], self.encoder_threads)
            encode_frames(container, stream, frames, 0, self.fps)
            for packet in stream.encode():
                container.mux(packet)

    @staticmethod
    def _stats(frames: list[np.ndarray]) -> dict[str, np.ndarray] | None:
        if len(frames) < 2:
            return None
        picked = np.linspace(0, len(frames) - 1, min(STATS_FRAMES, len(frames))).round().astype(int)
        sample = [frames[i] for i in picked]
        if sample[0].dtype == np.uint8:
            return image_stats(sample)
        from lerobot.datasets.compute_stats import RunningQuantileStats, auto_downsample_height_width

        tracker = RunningQuantileStats()
        for frame in sample:
            chw = auto_downsample_height_width(frame.transpose(2, 0, 1))
            tracker.update(chw.transpose(1, 2, 0).reshape(-1, chw.shape[0]))
        return tracker.get_statistics()

    def finish_episode(self) -> dict[str, tuple[Path, dict | None]]:
        if not self._episode_active:
            raise RuntimeError("No active episode to finish.")
        results = {}
        for key, frames in self._frames.items():
            path = Path(tempfile.mkdtemp(dir=self._temp_dir)) / f"{key.replace('/', '_')}_buffered.mp4"
            self._encode(frames, path)
            results[key] = (path, self._stats(frames))
        self._frames, self._episode_active = {}, False
        return results

    def cancel_episode(self) -> None:
        self._frames, self._episode_active = {}, False

    def close(self) -> None:
        self.cancel_episode()


def use_buffered_encoder(dataset: Any, rgb_encoder: Any) -> None:
    """Give a write-mode ``LeRobotDataset`` a fresh ``DatasetWriter`` that encodes with
    ``BufferedVideoEncoder`` (same metadata, same files, same format)."""
    from lerobot.datasets.dataset_writer import DatasetWriter

    skip_identity_embedding()
    if dataset.writer is not None:
        # Nothing was written through the writer being replaced; mark it finalized so that its
        # __del__ does not finalize the metadata it shares with the new one.
        dataset.writer._finalized = True
    dataset.writer = DatasetWriter(
        meta=dataset.meta,
        root=dataset.root,
        rgb_encoder=rgb_encoder,
        depth_encoder=None,
        encoder_threads=None,
        batch_encoding_size=1,
        streaming_encoder=BufferedVideoEncoder(dataset.meta.fps, rgb_encoder),
        initial_frames=dataset.meta.total_frames,
    )


def skip_identity_embedding() -> None:
    """Make LeRobot's writer skip ``embed_images`` when it would change nothing.

    ``DatasetWriter._save_episode_data`` passes every episode through ``io_utils.embed_images``, a
    row-by-row ``datasets.map`` (about 3 ms per frame here, a third of the writer's time) that only
    rewrites features needing storage embedding (``datasets.Image`` and the like). Episodes of video
    datasets have none, so the wrapper returns them unchanged; any other dataset goes through the
    original function.
    """
    from datasets.features.features import require_storage_embed
    from lerobot.datasets import dataset_writer

    original = dataset_writer.embed_images
    if getattr(original, "lcla_skips_identity", False):
        return

    def embed_images(dataset):
        if not any(require_storage_embed(f) for f in dataset.features.values()):
            return dataset
        return original(dataset)

    embed_images.lcla_skips_identity = True  # type: ignore[attr-defined]
    dataset_writer.embed_images = embed_images


# ---------------------------------------------------------------------------------------------- reading
def decode_frames(path: Path, from_timestamp: float, count: int, fps: int) -> np.ndarray:
    """``count`` frames (N, H, W, 3) uint8 of ``path`` starting at ``from_timestamp`` seconds."""
    import av

    frames: list[np.ndarray] = []
    tolerance = 0.5 / fps
    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            container.seek(int(from_timestamp / stream.time_base), stream=stream, backward=True, any_frame=False)
            for frame in container.decode(stream):
                if frame.time is None or frame.time < from_timestamp - tolerance:
                    continue
                frames.append(frame.to_ndarray(format="rgb24"))
                if len(frames) == count:
                    break
    except Exception as exc:
        raise DatasetError(f"{path}: could not decode video ({type(exc).__name__}: {exc})") from exc
    if len(frames) != count:
        raise DatasetError(f"{path}: expected {count} frames from t={from_timestamp:.3f} s, decoded {len(frames)}")
    return np.stack(frames)
