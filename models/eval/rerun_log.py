"""Evaluation rollouts in Rerun, laid out as ``lcla-browse`` lays out a dataset (its functions draw them).

One ``.rrd`` per room (``eval_<room>.rrd`` beside the results): the room's map, then every traced episode
of every policy on the ``frame`` / ``time`` timelines, one after the other: the ego camera, LCLAA's
(and LCBC's) patch attention alpha as a heatmap over the camera image (``attention/ego``), the wheel
actions, ||z_hat - z|| over time (``latent/error``; the privileged z is computed for analysis only),
the prompt, the trajectory on the map and the outcome. Every recording carries the browse blueprint.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from lcla_data import schema
from lcla_data.browse import (
    BrowseConfig,
    blueprint,
    log_camera,
    log_goal_and_prompt,
    log_room,
    log_trajectory,
    set_time,
)
from recorders.episodes import outcome_name
from recorders.sim import make_env
from recorders.sim.layout import room_layout

logger = logging.getLogger(__name__)


class _Stream:
    """The ``rerun`` module bound to one recording: ``lcla_data.browse``'s helpers take ``rr`` and call
    ``rr.log`` / ``rr.send_columns`` / ``rr.set_time`` on it."""

    _BOUND = ("log", "send_columns", "set_time", "send_blueprint")

    def __init__(self, rr: Any, recording: Any):
        self._rr, self._recording = rr, recording

    def __getattr__(self, name: str) -> Any:
        return getattr(self._recording if name in self._BOUND else self._rr, name)


def attention_overlay(image: np.ndarray, alpha: np.ndarray) -> np.ndarray | None:
    """``alpha`` (N patch weights, N a square) as an inferno heatmap blended over ``image`` (H, W, 3) uint8;
    None when the patches do not form a square grid."""
    from matplotlib import colormaps

    side = int(round(np.sqrt(alpha.size)))
    if side * side != alpha.size:
        return None
    grid = alpha.reshape(side, side).astype(np.float64)
    grid = (grid - grid.min()) / max(float(np.ptp(grid)), 1e-12)
    h, w = image.shape[:2]
    rows = np.minimum((np.arange(h) * side) // h, side - 1)
    cols = np.minimum((np.arange(w) * side) // w, side - 1)
    heat = colormaps["inferno"](grid[np.ix_(rows, cols)])[..., :3] * 255.0
    return (0.45 * image.astype(np.float64) + 0.55 * heat).astype(np.uint8)


class EvalRecorder:
    """Collects traced rollouts into per-room ``.rrd`` files next to ``path`` (``eval.rrd`` -> ``eval_room_a.rrd``)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self._streams: dict[str, tuple[_Stream, Any]] = {}
        self._frame: dict[str, int] = {}
        self._episodes: dict[str, int] = {}
        self.files: list[Path] = []

    def _stream(self, env_config: Any) -> tuple[_Stream, dict[str, Any]]:
        import rerun as rr

        room = env_config.room
        if room not in self._streams:
            layout = room_layout(make_env(env_config.with_overrides(image_size=(16, 16))))
            recording = rr.RecordingStream(f"lcla/eval/{room}", recording_id=f"{self.path.stem}-{room}")
            target = self.path.with_name(f"{self.path.stem}_{room}.rrd")
            target.parent.mkdir(parents=True, exist_ok=True)
            recording.save(target)
            stream = _Stream(rr, recording)
            stream.send_blueprint(blueprint(schema.DEFAULT_CAMERA, [], evaluation=True))
            log_room(stream, layout)
            self._streams[room] = (stream, layout)
            self._frame[room] = 0
            self._episodes[room] = 0
            self.files.append(target)
        return self._streams[room]

    def log_rollouts(self, policy: str, env_config: Any, records: list[dict[str, Any]]) -> None:
        if not records:
            return
        rr, layout = self._stream(env_config)
        room, fps = env_config.room, int(layout["fps"])
        for record in records:
            trace = record["trace"]
            n = len(trace.pose)
            if n == 0:
                continue
            ep = self._episodes[room]
            frame_index = np.arange(self._frame[room], self._frame[room] + n)
            seconds = frame_index / fps
            times = [rr.TimeColumn("frame", sequence=frame_index), rr.TimeColumn("time", duration=seconds)]
            browse_cfg = BrowseConfig()
            if trace.image:
                frames = np.stack(trace.image)
                log_camera(rr, f"camera/{schema.DEFAULT_CAMERA}", ep, frames, frame_index, seconds, fps, browse_cfg)
                alphas = [e.get("alpha") for e in trace.extras]
                if all(a is not None for a in alphas):
                    overlays = [attention_overlay(img, a) for img, a in zip(frames, alphas, strict=True)]
                    if all(o is not None for o in overlays):
                        log_camera(
                            rr,
                            f"attention/{schema.DEFAULT_CAMERA}",
                            ep,
                            np.stack(overlays),
                            frame_index,
                            seconds,
                            fps,
                            browse_cfg,
                        )
            action = np.stack(trace.action).astype(np.float64)
            for i, side in enumerate(("left", "right")):
                rr.send_columns(f"action/{side}", indexes=times, columns=rr.Scalars.columns(scalars=action[:, i]))
            errors = [e.get("latent_error") for e in trace.extras]
            if errors and all(e is not None for e in errors):
                rr.send_columns(
                    f"latent/error/{policy}",
                    indexes=times,
                    columns=rr.Scalars.columns(scalars=np.asarray(errors, np.float64)),
                )
            set_time(rr, int(frame_index[0]), float(seconds[0]))
            log_goal_and_prompt(
                rr, ep, record["goal"], f"[{policy}] {record['prompt']}", np.asarray(trace.goal_position, float), layout
            )
            log_trajectory(rr, np.stack(trace.pose), frame_index, seconds)
            outcome = outcome_name(record)
            rr.log(
                "outcome",
                rr.TextLog(
                    f"[{policy}] episode {ep} ({record['goal']}, seed {record['seed']}): {outcome}; SPL "
                    f"{record['spl']:.3f}, path {record['path_length']:.2f} m, geodesic "
                    f"{record['shortest_path_length']:.2f} m, {n} steps"
                ),
            )
            self._frame[room] += n + fps  # a second's gap between episodes
            self._episodes[room] += 1

    def close(self) -> None:
        for stream, _ in self._streams.values():
            stream._recording.flush()
            stream._recording.disconnect()
        for f in self.files:
            logger.info("Rerun recording -> %s (%.2f MB)", f, f.stat().st_size / 1e6 if f.exists() else 0.0)
