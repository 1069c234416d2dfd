"""The episode format: every feature key, shape and meta file name of an lcla dataset, in one place.

An lcla dataset is a LeRobot v3.0 dataset (``meta/info.json``, ``data/``, ``videos/``) with these
per-frame features plus two lcla meta files:

* ``meta/lcla_prompts.json``: the room's full prompt set (goal -> prompts), shared by train and eval;
* ``meta/lcla_room.json``: the room layout for the top-down map (bounds, walls, object footprints and
  names, obstacle cluster centres, goal positions, success radius), the recorder's settings and the
  expert it recorded.

Episode metadata (seed, outcome, path lengths, goal variant) is stored as per-frame columns constant
over an episode (``episode.*``), so it survives every LeRobot tool that splits, merges or filters
datasets without lcla-specific code; the parquet files store such columns run-length encoded.

Feature keys are plain strings so nothing here imports lerobot (importing it takes seconds).
"""

from __future__ import annotations

from typing import Any

FPS = 30  # control rate: one control step is 2/60 s (paper App. "Environment and Simulation Settings")
NUM_OBSTACLE_CLUSTERS = 50  # K obstacle clusters in the state (paper App. "Observation Space")
# The privileged state, index by index (paper App. "Observation Space"): goal in the body frame, its
# bearing, planar and yaw velocity, wheel speeds, then (x, y, distance) of each obstacle cluster.
STATE_NAMES: tuple[str, ...] = (
    "goal_x",
    "goal_y",
    "sin_bearing",
    "cos_bearing",
    "vel_x",
    "vel_y",
    "yaw_rate",
    "wheel_vel_left",
    "wheel_vel_right",
) + tuple(f"obstacle_{k}_{f}" for k in range(NUM_OBSTACLE_CLUSTERS) for f in ("x", "y", "dist"))
STATE_DIM = len(STATE_NAMES)  # 159 = 9 base + 50 x 3 obstacle clusters
ACTION_DIM = 2  # [a_L, a_R] wheel commands in [-1, 1]
LATENT_DIMS: tuple[int, ...] = (512, 256, 128)  # the expert's latent taps (paper: obs -> 512 -> 256 -> 128)
DEFAULT_LATENT_DIM = 256
DEFAULT_CAMERA = "ego"
DEFAULT_IMAGE_SIZE: tuple[int, int] = (224, 224)  # (height, width)
NUM_AUGMENTED_VIEWS = 4  # paper: four augmented views per frame

# --- feature keys
STATE = "observation.environment_state"
# The robot's proprioception, what a real robot measures about itself (LeRobot's name for it); the
# privileged 159-d vector above is the simulator's state. Units: m/s, rad/s, rad/s, rad/s; all in the
# body frame (x forward). Stock LeRobot policies (ACT, diffusion, VQ-BeT) read this key.
ROBOT_STATE = "observation.state"
# Named as in STATE_NAMES: each is that entry of the privileged state (``robot_state_indices``).
ROBOT_STATE_NAMES: tuple[str, ...] = ("vel_x", "yaw_rate", "wheel_vel_left", "wheel_vel_right")
ACTION = "action"
ROBOT_POSE = "robot.pose"
GOAL_INDEX = "goal.index"
GOAL_POSITION = "goal.position"
GOAL_VARIANT = "goal.variant"
EPISODE_SEED = "episode.seed"
EPISODE_OUTCOME = "episode.outcome"
EPISODE_PATH_LENGTH = "episode.path_length"
EPISODE_SHORTEST_PATH = "episode.shortest_path_length"
TASK = "task"  # LeRobot's per-frame language instruction: the episode's prompt

# Outcome codes stored in ``episode.outcome``.
OUTCOMES: tuple[str, ...] = ("success", "collision", "timeout")

# --- meta files (relative to the dataset root)
PROMPTS_META = "meta/lcla_prompts.json"
ROOM_META = "meta/lcla_room.json"
AUGMENT_META = "meta/lcla_augment.json"
LCLA_FORMAT_VERSION = 1


def robot_state_indices() -> list[int]:
    """Where each ``observation.state`` entry sits in ``observation.environment_state``."""
    return [STATE_NAMES.index(name) for name in ROBOT_STATE_NAMES]


def image_key(camera: str = DEFAULT_CAMERA) -> str:
    return f"observation.images.{camera}"


DEPTH_MAX_M = 10.0  # depth video: uint8 gray = round(255 * min(depth, DEPTH_MAX_M) / DEPTH_MAX_M), ~4 cm per level


def depth_key(camera: str = DEFAULT_CAMERA) -> str:
    """The optional depth view of ``camera`` (``lcla-record --depth true``): ``observation.images.ego_depth``."""
    return f"observation.images.{camera}_depth"


def encode_depth(depth_m: Any) -> Any:
    """(..., H, W) metres -> (..., H, W, 3) uint8 (gray in all three channels: LeRobot videos are RGB)."""
    import numpy as np

    gray = np.round(np.clip(depth_m, 0.0, DEPTH_MAX_M) * (255.0 / DEPTH_MAX_M)).astype(np.uint8)
    return np.repeat(gray[..., None], 3, axis=-1)


def decode_depth(frames: Any) -> Any:
    """The inverse of ``encode_depth`` up to its ~4 cm quantisation (uint8 HWC or float CHW in [0, 1])."""
    import numpy as np

    frames = np.asarray(frames)
    if frames.dtype == np.uint8:
        return frames[..., 0].astype(np.float32) * (DEPTH_MAX_M / 255.0)
    return frames[..., 0, :, :].astype(np.float32) * DEPTH_MAX_M


def latent_key(latent_dim: int) -> str:
    if latent_dim not in LATENT_DIMS:
        raise ValueError(f"latent_dim: expected one of {LATENT_DIMS}, found {latent_dim!r}")
    return f"expert.latent_{latent_dim}"


def augmented_key(view: int, camera: str = DEFAULT_CAMERA) -> str:
    """Camera key of augmented view ``view`` (0-based) of ``camera``: ``observation.images.ego_aug0``."""
    return f"observation.images.{camera}_aug{view}"


LATENT_KEYS: tuple[str, ...] = tuple(latent_key(d) for d in LATENT_DIMS)


def _vector(dim: int, names: list[str] | None = None, dtype: str = "float32") -> dict[str, Any]:
    return {"dtype": dtype, "shape": (dim,), "names": names}


def image_feature(image_size: tuple[int, int] = DEFAULT_IMAGE_SIZE) -> dict[str, Any]:
    height, width = image_size
    return {"dtype": "video", "shape": (height, width, 3), "names": ["height", "width", "channels"]}


def recording_features(
    image_size: tuple[int, int] = DEFAULT_IMAGE_SIZE,
    camera: str = DEFAULT_CAMERA,
    state_dim: int = STATE_DIM,
    depth: bool = False,
) -> dict[str, dict[str, Any]]:
    """The LeRobot ``features`` dict of a recorded dataset (without LeRobot's own index columns); ``depth`` adds
    the camera's depth video (``depth_key``, ``encode_depth``)."""
    features: dict[str, dict[str, Any]] = {
        image_key(camera): image_feature(image_size),
        **({depth_key(camera): image_feature(image_size)} if depth else {}),
        STATE: _vector(state_dim),
        ROBOT_STATE: _vector(len(ROBOT_STATE_NAMES), list(ROBOT_STATE_NAMES)),
        ACTION: _vector(ACTION_DIM, ["left_wheel", "right_wheel"]),
        ROBOT_POSE: _vector(3, ["x", "y", "yaw"]),
        GOAL_INDEX: _vector(1, None, "int64"),
        GOAL_POSITION: _vector(2, ["x", "y"]),
        GOAL_VARIANT: _vector(1, None, "int64"),
        EPISODE_SEED: _vector(1, None, "int64"),
        EPISODE_OUTCOME: _vector(1, None, "int64"),
        EPISODE_PATH_LENGTH: _vector(1),
        EPISODE_SHORTEST_PATH: _vector(1),
    }
    for dim in LATENT_DIMS:
        features[latent_key(dim)] = _vector(dim)
    return features


# Features every lcla command needs in a dataset it reads (the camera is checked separately).
REQUIRED_FEATURES: tuple[str, ...] = (STATE, ACTION, ROBOT_POSE, GOAL_INDEX, GOAL_POSITION, *LATENT_KEYS)
