"""The dataset card of an lcla recording (``README.md`` at the dataset root), filled from its ``meta/``.

LeRobot's own layout (``lerobot.datasets.utils.create_lerobot_dataset_card``: the ``LeRobot`` tag, the
``robotics`` task category, the parquet ``configs``, ``meta/info.json``), extended with what an lcla
recording adds: room, start mode, goals, prompt set, features table, expert, augmentation, stats and
the ``lcla-record`` command that reproduces it."""

from __future__ import annotations

import json
import logging
import shlex
from dataclasses import asdict
from pathlib import Path
from typing import Any

from lcla_data import schema
from lcla_data.dataset import check_files, read_episodes, read_info, read_meta
from lcla_data.files import read_json

from .common import HOMEPAGE, LICENSE, PAPER, expert_hash, flags, fmt, table, template

logger = logging.getLogger(__name__)

RECORD_FLAGS = (
    "repo_id",
    "num_frames",
    "seed",
    "keep",
    "num_workers",
    "stochastic",
    "noise_std",
    "camera",
    "expert",
    "random_expert_seed",
)


def _changed(found: dict[str, Any], default: dict[str, Any]) -> dict[str, Any]:
    """The entries of ``found`` that differ from ``default`` (nested dicts compared field by field)."""
    out: dict[str, Any] = {}
    for key, value in found.items():
        base = default.get(key)
        if isinstance(value, dict) and isinstance(base, dict):
            sub = _changed(value, base)
            if sub:
                out[key] = sub
        elif json.loads(json.dumps(base, default=str)) != value:
            out[key] = value
    return out


def record_command(root: Path, recording: dict[str, Any]) -> str:
    """The ``lcla-record`` command that reproduces a recording: its stored settings that differ from today's
    defaults (``recording`` is ``meta/lcla_room.json``'s ``recording``)."""
    from recorders.record_config import RecordConfig  # lazy: mujoco

    top = {k: recording[k] for k in RECORD_FLAGS if k in recording}
    if top.get("random_expert_seed") is None:
        top.pop("random_expert_seed", None)
    default = RecordConfig()  # its env and video defaults (a flag changes one field of them: lcla_data.cli)
    nested = {
        "env": _changed(recording.get("env", {}), asdict(default.env)),
        "video": _changed(recording.get("video", {}), asdict(default.video)),
    }
    return shlex.join(["lcla-record", "--root", root.name]) + " " + " ".join(flags({**top, **nested}))


def _stats_rows(stats: dict[str, Any], features: dict[str, Any]) -> list[list[Any]]:
    rows = []
    for key, feature in features.items():
        s = stats.get(key)
        if s is None or feature["dtype"] in ("video", "image") or key.startswith("expert.latent"):
            continue
        mean, std = s.get("mean"), s.get("std")
        lo, hi = s.get("min"), s.get("max")
        if len(mean) > 4:  # a wide vector: one summary number per statistic
            rows.append(
                [
                    f"`{key}` ({len(mean)} dims, averaged)",
                    fmt(sum(mean) / len(mean)),
                    fmt(sum(std) / len(std)),
                    fmt(min(lo)),
                    fmt(max(hi)),
                ]
            )
        else:
            rows.append(
                [
                    f"`{key}`",
                    ", ".join(fmt(v) for v in mean),
                    ", ".join(fmt(v) for v in std),
                    ", ".join(fmt(v) for v in lo),
                    ", ".join(fmt(v) for v in hi),
                ]
            )
    return rows


def dataset_card(root: str | Path, repo_id: str | None = None):
    """The ``DatasetCard`` of the lcla dataset at ``root`` (validated against the Hub's metadata schema)."""
    from huggingface_hub import DatasetCard, DatasetCardData

    root = Path(root)
    info = read_info(root)
    check_files(root, info)  # a card never claims frames its files do not hold
    room = read_meta(root, schema.ROOM_META)
    prompts = read_meta(root, schema.PROMPTS_META)
    augment = read_meta(root, schema.AUGMENT_META, required=False) or None
    stats = read_json(root / "meta" / "stats.json", "LeRobot statistics (meta/stats.json)")
    episodes = read_episodes(root)
    recording = room.get("recording", {})
    if augment:  # an augmented copy: the recording settings are its source's, carried in its meta
        logger.info("%s: augmented dataset (%d views per frame)", root, augment["num_views"])
    env = recording.get("env", {})
    outcome_names = room.get("outcomes", list(schema.OUTCOMES))
    outcomes = {name: 0 for name in outcome_names}
    for ep in episodes:
        value = ep.get("episode.outcome") or ep.get("stats/episode.outcome/min")
        if isinstance(value, list):
            value = value[0]
        if value is not None:
            outcomes[outcome_names[int(value)]] += 1
    expert = room.get("expert", {})
    source = recording.get("expert")
    features = [
        [f"`{k}`", f["dtype"], "x".join(map(str, f["shape"])), schema_note(k)] for k, f in info["features"].items()
    ]
    goals = [
        [g["index"], g["name"], g["label"], len(prompts["goals"].get(g["name"], {}).get("prompts", []))]
        for g in room.get("goals", [])
    ]
    prompt_rows = [[goal, p["kind"], p["text"]] for goal, spec in prompts["goals"].items() for p in spec["prompts"]]
    repo = repo_id or room.get("repo_id") or info.get("repo_id")
    card_data = DatasetCardData(
        license=LICENSE,
        pretty_name=f"lcla {room['room']} expert recording",
        task_categories=["robotics"],
        tags=["LeRobot", "lcla", "vision-language-navigation", "mujoco", room["room"]],
        configs=[{"config_name": "default", "data_files": "data/*/*.parquet"}],
    )
    values = {
        "repo_id": repo,
        "room": room["room"],
        "info": info,
        "env": env,
        "recording": recording,
        "start": env.get("start", "?"),
        "fps": info["fps"],
        "camera": room.get("camera"),
        "image_size": room.get("image_size"),
        "latent_dims": room.get("latent_dims"),
        "action_tap": room.get("action_tap"),
        "outcomes": outcomes,
        "augment": augment,
        "expert_source": expert.get("source", "?"),
        "expert_hash": expert.get("weights_hash") or expert_hash(source, recording.get("random_expert_seed")),
        "expert_architecture": expert.get("architecture", {}),
        "features_table": table(["key", "dtype", "shape", "meaning"], features),
        "goals_table": table(["index", "goal", "label", "prompts"], goals),
        "prompts_table": table(["goal", "kind", "prompt"], prompt_rows),
        "stats_table": table(["feature", "mean", "std", "min", "max"], _stats_rows(stats, info["features"])),
        "record_command": record_command(root, recording) if recording else "?",
        "wall_seconds": recording.get("wall_seconds"),
        "license": LICENSE,
        "paper": PAPER,
        "url": HOMEPAGE,
        "info_json": json.dumps({k: v for k, v in info.items() if k != "features"}, indent=2),
    }
    return DatasetCard.from_template(card_data, template_str=template("dataset_card.md"), **values)


def schema_note(key: str) -> str:
    """One line on what a feature holds (the keys of ``lcla_data.schema``)."""
    if key.startswith("observation.images."):
        return "egocentric RGB camera" + (" (augmented view)" if "_aug" in key else "")
    if key.startswith("expert.latent_"):
        return f"the frozen expert's latent at tap d_z = {key.rsplit('_', 1)[1]}"
    return {
        "observation.environment_state": "privileged state: 9 base + 50x3 obstacle clusters",
        "observation.state": "proprioception",
        "action": "wheel commands in [-1, 1] (the expert's deterministic action)",
        "robot.pose": "x, y, yaw in the world frame",
        "goal.index": "index into the room's goals",
        "goal.position": "goal position (x, y)",
        "goal.variant": "which instance of the goal object",
        "episode.seed": "the env seed of the episode",
        "episode.outcome": "success / collision / timeout index",
        "episode.path_length": "metres driven",
        "episode.shortest_path_length": "exact geodesic from the start (SPL)",
    }.get(key, "LeRobot bookkeeping")
