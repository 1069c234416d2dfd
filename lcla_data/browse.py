"""``lcla-browse``: log an lcla dataset to Rerun.

For each selected episode: the egocentric camera and its augmented views (the stored
``_aug<k>`` cameras of an augmented dataset, or views computed on the fly with ``lcla_data.augmentations``
for a recorded one), a top-down map of the room (walls, objects with names, obstacle cluster
centres, the goal and its success radius, the trajectory so far, the robot's heading), the prompt,
the action and latent time series, and the episode's outcome. Timelines: ``frame`` (the dataset's
global frame index) and ``time`` (seconds, ``frame / fps``).

Images are logged as H.264 video assets, one per camera and episode, re-encoded in memory from the
decoded frames with ``rr.VideoFrameReference`` per frame; that keeps a 150-frame episode with five
cameras well under a megabyte (``--image_format jpeg`` logs JPEG frames instead, for viewers without
H.264 support). The dataset is read with pyarrow and PyAV directly, without importing LeRobot, so
browsing starts in about a second. ``--web`` serves the recording in Rerun's web viewer (``lcla_data.web_viewer``).

Usage::

    lcla-browse --root outputs/datasets/room_a_demo --episodes "[0]" --save ep0.rrd
    lcla-browse --root outputs/datasets/room_a_demo_aug --spawn true
"""

from __future__ import annotations

import dataclasses
import io
import logging
import shutil
import signal
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from . import schema
from .augmentations import augment_views
from .cli import check_choices, run_cli
from .dataset import (
    DatasetError,
    check_files,
    check_latent_widths,
    quiet_media_logs,
    read_episodes,
    read_frames,
    read_info,
    read_meta,
    read_tasks,
    require_features,
    video_file,
)
from .video import VideoConfig, decode_frames
from .web_viewer import serve_web

logger = logging.getLogger(__name__)

BROWSE_FEATURES = (schema.ACTION, schema.ROBOT_POSE, schema.GOAL_INDEX, schema.GOAL_POSITION, *schema.LATENT_KEYS)
EPISODE_FEATURES = (
    schema.EPISODE_OUTCOME,
    schema.EPISODE_PATH_LENGTH,
    schema.EPISODE_SHORTEST_PATH,
    schema.EPISODE_SEED,
)


def rerun_video() -> VideoConfig:
    """H.264 for Rerun's video assets: a bigger GOP and CRF than recordings (played in order, previews)."""
    return VideoConfig(crf=28, gop=30)


Views = Literal["auto", "stored", "computed", "none"]
ImageFormat = Literal["video", "jpeg"]


@dataclass
class BrowseConfig:
    """``lcla-browse`` settings. Most often changed: ``root``, ``episodes``, ``save`` / ``spawn`` / ``web``."""

    root: Path = Path("outputs/datasets/room_a_expert")  # an lcla dataset (recorded or augmented)
    episodes: list[int] | None = None  # episodes to log (None: all)
    save: Path | None = None  # write an .rrd file here
    spawn: bool = False  # open a native viewer
    web: bool = False  # serve Rerun's web viewer (the recording is saved first, to --save or a temp file)
    web_host: str = "127.0.0.1"  # interface the web viewer and its gRPC server listen on (0.0.0.0: all)
    web_port: int = 9090  # HTTP port of the web viewer (its gRPC server takes the next one)
    camera: str = schema.DEFAULT_CAMERA  # camera name in the dataset
    views: Views = "auto"  # augmented views; auto: stored, else computed
    num_views: int = schema.NUM_AUGMENTED_VIEWS  # augmented views per frame
    seed: int = 0  # seed of computed views (lcla-augment's default)
    image_format: ImageFormat = "video"  # video: one H.264 asset per camera and episode
    video: VideoConfig = field(default_factory=rerun_video)  # the logged videos' H.264 settings (Rerun plays H.264)
    jpeg_quality: int = 75  # JPEG quality with image_format=jpeg


# ---------------------------------------------------------------------------------------------- video assets
def encode_mp4(frames: np.ndarray, fps: int, video: VideoConfig | None = None) -> bytes:
    """H.264 (no B-frames) MP4 in memory, what Rerun's ``AssetVideo`` plays."""
    import av

    video = video or rerun_video()
    if video.vcodec != "h264":
        raise DatasetError(f"video.vcodec: Rerun plays H.264 video assets; found {video.vcodec!r}, expected 'h264'")
    quiet_media_logs()

    buffer = io.BytesIO()
    with av.open(buffer, mode="w", format="mp4") as container:
        stream = container.add_stream("libx264", rate=fps)
        stream.height, stream.width = frames.shape[1:3]
        stream.pix_fmt = "yuv420p"
        stream.options = {"preset": video.preset or "medium", "crf": str(video.crf), "g": str(video.gop), "bf": "0"}
        for image in frames:
            for packet in stream.encode(av.VideoFrame.from_ndarray(image, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return buffer.getvalue()


# ---------------------------------------------------------------------------------------------- logging
def _rgb(rgba: list[float]) -> list[int]:
    return [int(255 * c) for c in rgba[:3]]


def _circle(x: float, y: float, r: float, n: int = 48) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, n + 1)
    return np.stack([x + r * np.cos(a), y + r * np.sin(a)], axis=1)


def log_room(rr, room: dict[str, Any]) -> None:
    """The static top-down map under ``map/``: x right, y up (world frame), metres."""
    x0, y0, x1, y1 = room["bounds"]
    rr.log(
        "map/bounds",
        rr.LineStrips2D([[[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]], colors=[[120, 120, 120]], radii=0.01),
        static=True,
    )
    rr.log(
        "map/walls",
        rr.LineStrips2D(
            [[w["from"], w["to"]] for w in room["walls"]],
            radii=[w["thickness"] / 2 for w in room["walls"]],
            colors=[[60, 60, 60]],
        ),
        static=True,
    )
    for group, color_of in (("objects", lambda o: _rgb(o["rgba"])), ("clutter", lambda o: [150, 150, 150])):
        strips, colors, labels = [], [], []
        for obj in room[group]:
            for part in obj["footprint"]:
                shape = part.get("polygon")
                strip = np.asarray([*shape, shape[0]]) if shape else _circle(*part["circle"], n=24)
                strips.append(strip)
                colors.append(color_of(obj))
                labels.append(None)
            labels[-1] = obj["label"]  # one label per object
        rr.log(
            f"map/{group}",
            rr.LineStrips2D(strips, colors=colors, radii=0.015, labels=[lbl or "" for lbl in labels]),
            static=True,
        )
    rr.log(
        "map/obstacle_clusters",
        rr.Points2D(room["obstacle_clusters"], radii=0.04, colors=[[230, 120, 30]]),
        static=True,
    )
    rr.log("map/start", rr.Points2D([room["start"]], radii=0.08, colors=[[0, 160, 255]], labels=["start"]), static=True)


def log_camera(
    rr,
    entity: str,
    episode: int,
    frames: np.ndarray,
    frame_index: np.ndarray,
    seconds: np.ndarray,
    fps: int,
    cfg: BrowseConfig,
) -> None:
    times = [rr.TimeColumn("frame", sequence=frame_index), rr.TimeColumn("time", duration=seconds)]
    if cfg.image_format == "video":
        # One asset per camera and episode, referenced by path: several episodes can share a camera entity.
        asset_path = f"videos/{entity.split('/', 1)[1]}/episode_{episode:06d}"
        asset = rr.AssetVideo(contents=encode_mp4(frames, fps, cfg.video), media_type="video/mp4")
        rr.log(asset_path, asset, static=True)
        stamps = asset.read_frame_timestamps_nanos()
        rr.send_columns(
            entity,
            indexes=times,
            columns=rr.VideoFrameReference.columns(timestamp=stamps, video_reference=[asset_path] * len(stamps)),
        )
        return
    for i, image in enumerate(frames):
        rr.set_time("frame", sequence=int(frame_index[i]))
        rr.set_time("time", duration=float(seconds[i]))
        rr.log(entity, rr.Image(image).compress(jpeg_quality=cfg.jpeg_quality))


def _episode_cameras(
    root: Path, info: dict[str, Any], episode: dict[str, Any], cfg: BrowseConfig
) -> dict[str, np.ndarray]:
    """Camera name -> (N, H, W, 3) frames: the camera, then its stored or computed augmented views."""

    fps, n = int(info["fps"]), int(episode["length"])

    def frames_of(key: str) -> np.ndarray:
        return decode_frames(
            video_file(root, info, episode, key), float(episode[f"videos/{key}/from_timestamp"]), n, fps
        )

    cams = {cfg.camera: frames_of(schema.image_key(cfg.camera))}
    stored = [k for k in (schema.augmented_key(v, cfg.camera) for v in range(cfg.num_views)) if k in info["features"]]
    mode = cfg.views if cfg.views != "auto" else ("stored" if stored else "computed")
    if mode == "stored":
        for v, key in enumerate(stored):
            cams[f"{cfg.camera}_aug{v}"] = frames_of(key)
    elif mode == "computed":
        import torch

        torch.set_num_threads(1)
        views = (
            augment_views(
                torch.from_numpy(cams[cfg.camera]).permute(0, 3, 1, 2).contiguous(),
                cfg.num_views,
                [cfg.seed, int(episode["episode_index"])],
            )
            .permute(0, 1, 3, 4, 2)
            .numpy()
        )
        for v in range(cfg.num_views):
            cams[f"{cfg.camera}_aug{v}"] = views[:, v]
    return cams


def _log_series(rr, data: dict[str, np.ndarray], times: list) -> None:
    """Wheel actions, and per latent tap its norm and a few channels."""
    action = data[schema.ACTION].astype(np.float64)
    for i, side in enumerate(("left", "right")):
        rr.send_columns(f"action/{side}", indexes=times, columns=rr.Scalars.columns(scalars=action[:, i]))
    for dim in schema.LATENT_DIMS:
        z = data[schema.latent_key(dim)].astype(np.float64)
        rr.send_columns(
            f"latent/norm/{dim}", indexes=times, columns=rr.Scalars.columns(scalars=np.linalg.norm(z, axis=1))
        )
        for i in range(4):  # a few channels of each tap next to its norm
            rr.send_columns(f"latent/z{dim}/{i}", indexes=times, columns=rr.Scalars.columns(scalars=z[:, i]))


def set_time(rr, frame: int, seconds: float) -> None:
    rr.set_time("frame", sequence=frame)
    rr.set_time("time", duration=seconds)


def log_goal_and_prompt(rr, ep: int, goal_name: str, prompt: str, goal: np.ndarray, room: dict[str, Any]) -> None:
    rr.log("map/goal", rr.Points2D([goal], radii=0.1, colors=[[0, 200, 0]], labels=[goal_name]))
    rr.log(
        "map/success_radius",
        rr.LineStrips2D([_circle(*goal, room["success_distance"])], colors=[[0, 200, 0]], radii=0.01),
    )
    rr.log("prompt", rr.TextDocument(f"episode {ep}: {prompt}\n\ngoal: {goal_name}"))


def log_trajectory(rr, pose: np.ndarray, frame_index: np.ndarray, seconds: np.ndarray) -> None:
    """The path so far and the robot's heading, per frame."""
    for i in range(len(pose)):
        set_time(rr, int(frame_index[i]), float(seconds[i]))
        rr.log("map/trajectory", rr.LineStrips2D([pose[: i + 1, :2]], colors=[[0, 120, 255]], radii=0.02))
        heading = 0.3 * np.array([np.cos(pose[i, 2]), np.sin(pose[i, 2])])
        rr.log("map/robot", rr.Arrows2D(origins=[pose[i, :2]], vectors=[heading], colors=[[0, 60, 200]]))


def _log_outcome(rr, ep: int, goal_name: str, data: dict[str, np.ndarray]) -> None:
    code = int(data[schema.EPISODE_OUTCOME][0])
    outcome = schema.OUTCOMES[code] if 0 <= code < len(schema.OUTCOMES) else f"unknown ({code})"
    rr.log(
        "outcome",
        rr.TextLog(
            f"episode {ep} ({goal_name}, seed {int(data[schema.EPISODE_SEED][0])}): {outcome}; path "
            f"{float(data[schema.EPISODE_PATH_LENGTH][0]):.2f} m, geodesic "
            f"{float(data[schema.EPISODE_SHORTEST_PATH][0]):.2f} m, {len(data['index'])} frames"
        ),
    )


def log_episode(
    rr,
    root: Path,
    info: dict[str, Any],
    episode: dict[str, Any],
    room: dict[str, Any],
    prompts: dict[str, Any],
    tasks: dict[int, str],
    cfg: BrowseConfig,
) -> None:
    """One episode: its cameras, action and latent series, goal, prompt, trajectory and outcome."""

    fps = int(info["fps"])
    start, stop = int(episode["dataset_from_index"]), int(episode["dataset_to_index"])
    columns = ["task_index", *BROWSE_FEATURES]
    columns += [k for k in EPISODE_FEATURES if k in info["features"]]
    data = read_frames(root, columns, start, stop)
    ep = int(episode["episode_index"])
    if len(data["index"]) != stop - start:
        raise ValueError(
            f"{root / 'data'}: episode {ep} lists frames {start}..{stop - 1} "
            f"but the parquet files hold {len(data['index'])} of them"
        )
    frame_index = data["index"].astype(np.int64)
    seconds = frame_index / fps
    times = [rr.TimeColumn("frame", sequence=frame_index), rr.TimeColumn("time", duration=seconds)]
    for name, frames in _episode_cameras(root, info, episode, cfg).items():
        log_camera(rr, f"camera/{name}", ep, frames, frame_index, seconds, fps, cfg)
    _log_series(rr, data, times)
    goal_names = list(prompts.get("goals", {})) or [g["name"] for g in room["goals"]]
    goal_name = goal_names[int(data[schema.GOAL_INDEX][0])]
    set_time(rr, int(frame_index[0]), float(seconds[0]))
    log_goal_and_prompt(
        rr, ep, goal_name, tasks.get(int(data["task_index"][0]), "?"), data[schema.GOAL_POSITION][0].astype(float), room
    )
    log_trajectory(rr, data[schema.ROBOT_POSE].astype(float), frame_index, seconds)
    if schema.EPISODE_OUTCOME in data:
        _log_outcome(rr, ep, goal_name, data)


def blueprint(camera: str = schema.DEFAULT_CAMERA, views: list[str] | None = None, evaluation: bool = False) -> Any:
    """The layout every lcla recording is sent with: the camera large with its augmented views beside it
    (in eval, LCLAA's attention over the camera), the top-down map large, actions in one plot, latent norms
    (in eval also ||z_hat - z||) in one plot, the prompt and the outcome as text."""
    import rerun.blueprint as rrb

    views = list(views or [])
    main = rrb.Spatial2DView(name=f"camera {camera}", origin=f"camera/{camera}")
    side = [rrb.Spatial2DView(name=v, origin=f"camera/{v}") for v in views]
    if evaluation:
        side.insert(0, rrb.Spatial2DView(name="attention (alpha)", origin="attention"))
    cameras = rrb.Horizontal(main, rrb.Vertical(*side), column_shares=[3, 1]) if side else main
    plots = [
        rrb.TimeSeriesView(name="actions", origin="action"),
        rrb.TimeSeriesView(
            name="latent norms" + (" and ||z_hat - z||" if evaluation else ""),
            origin="latent",
            contents=["+ latent/norm/**", "+ latent/error/**"],
        ),
    ]
    text = rrb.Horizontal(
        rrb.TextDocumentView(name="prompt", origin="prompt"), rrb.TextLogView(name="outcome", origin="outcome")
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(cameras, rrb.Spatial2DView(name="map", origin="map"), row_shares=[1, 1]),
            rrb.Vertical(*plots, text, row_shares=[2, 2, 1]),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def browse(cfg: BrowseConfig) -> Path | None:
    """Log ``cfg.episodes`` (default: all) of the dataset at ``cfg.root`` to Rerun; returns the ``.rrd`` path
    if saved."""

    check_choices(cfg)
    root = Path(cfg.root)
    info = read_info(root)
    require_features(root, info, [schema.image_key(cfg.camera), *BROWSE_FEATURES])
    check_latent_widths(root, info)
    check_files(root, info)
    room = read_meta(root, schema.ROOM_META)
    prompts = read_meta(root, schema.PROMPTS_META, required=False)
    table = read_episodes(root)
    selected = list(range(len(table))) if cfg.episodes is None else list(cfg.episodes)
    bad = [e for e in selected if not 0 <= e < len(table)]
    if bad:
        raise DatasetError(f"{root}: episode(s) {bad} out of range; the dataset has {len(table)} episodes")
    if not (cfg.save or cfg.spawn or cfg.web):
        raise ValueError("choose an output: --save x.rrd, --spawn true or --web true")

    import rerun as rr

    rr.init(f"lcla/{room.get('room', 'dataset')}", recording_id=f"{root.name}-{'-'.join(map(str, selected[:8]))}")
    if cfg.spawn:
        rr.spawn()
    save = Path(cfg.save) if cfg.save else None
    if cfg.web and save is None:  # lcla-browse passes its own temp file and removes it; here the caller does
        save = Path(tempfile.mkdtemp(prefix="lcla-browse-")) / "browse.rrd"
    if save:
        save.parent.mkdir(parents=True, exist_ok=True)
        rr.save(save)
    t0 = time.perf_counter()
    stored = [k for k in (schema.augmented_key(v, cfg.camera) for v in range(cfg.num_views)) if k in info["features"]]
    views = (
        []
        if cfg.views == "none" or (cfg.views == "stored" and not stored)
        else [
            f"{cfg.camera}_aug{v}" for v in range(len(stored) if stored and cfg.views != "computed" else cfg.num_views)
        ]
    )
    rr.send_blueprint(blueprint(cfg.camera, views))
    log_room(rr, room)
    tasks = read_tasks(root)
    for e in selected:
        log_episode(rr, root, info, table[e], room, prompts, tasks, cfg)
    if save and not cfg.spawn:
        rr.disconnect()
    logger.info(
        "logged %d episode(s) of %s in %.2f s%s",
        len(selected),
        root,
        time.perf_counter() - t0,
        f" to {save} ({save.stat().st_size / 1e6:.2f} MB)" if save and save.exists() else "",
    )
    return save


def _browse_command(cfg: BrowseConfig) -> None:
    temp = None
    if cfg.web and cfg.save is None:  # the recording the viewer serves, removed when it stops
        temp = Path(tempfile.mkdtemp(prefix="lcla-browse-"))
        cfg = dataclasses.replace(cfg, save=temp / "browse.rrd")
    previous = signal.signal(signal.SIGTERM, signal.default_int_handler)  # while logging, SIGTERM acts as Ctrl-C
    try:
        path = browse(cfg)
        if cfg.web and path is not None:
            serve_web(path, cfg.web_host, cfg.web_port)
    finally:
        signal.signal(signal.SIGTERM, previous)
        if temp is not None:
            shutil.rmtree(temp, ignore_errors=True)


def main(argv: list[str] | None = None) -> None:
    run_cli("browse", BrowseConfig, _browse_command, argv)


if __name__ == "__main__":
    main()
