"""Model cards of a backbone checkpoint (``lcla-tiny`` or any ``save_pretrained`` VLM directory) and of a
trained lcla policy (``lcla-train``'s ``pretrained_model``), filled from their ``config.json``s, the
safetensors headers, ``lcla_train_config.json`` and, for a policy, an ``lcla-eval`` results JSON."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from lcla_data.files import read_json, safetensors_parameters
from models.policy_types import POLICY_TYPES

from .common import HOMEPAGE, LICENSE, PAPER, fmt, table, template

logger = logging.getLogger(__name__)

TINY_NAME = "lcla-tiny"
PRETRAIN_SUMMARY = "training_summary.json"  # what lcla-pretrain-backbone writes beside the weights
EVAL_METRICS = (("success_rate", "Success rate"), ("spl", "SPL"), ("collision_rate", "Collision rate"))


# ---------------------------------------------------------------------------------------------- backbone
PROBE_RESULTS = "probe.json"  # lcla-backbone-probe's results (its --output), copied beside the weights


def config_flags(config: dict[str, Any], prefix: str = "") -> list[str]:
    """A nested config dict as draccus flags (``--corpus.rooms=46``): the command that reproduces it."""
    flags: list[str] = []
    for key, value in config.items():
        if isinstance(value, dict):
            flags += config_flags(value, f"{prefix}{key}.")
        else:
            value = f"[{','.join(map(str, value))}]" if isinstance(value, list) else value
            flags.append(f"--{prefix}{key}={value}")
    return flags


def pretrain_commands(summary: dict[str, Any]) -> list[str]:
    """The ``lcla-pretrain-backbone`` commands that produced ``summary``'s checkpoint: one per ``--steps`` of its
    ``schedule`` (the first from scratch, each next one resuming ``run_dir`` with a larger ``--steps``), or the one
    command of its config when it has no schedule or a single entry."""
    config, schedule = summary.get("config"), summary.get("schedule") or []
    if not config:
        return []
    if len(schedule) < 2:
        return [" ".join(["lcla-pretrain-backbone", *config_flags(config)])]
    commands = []
    for i, segment in enumerate(schedule):
        flags = config_flags({**config, "steps": segment["steps"]})
        stop = schedule[i + 1]["from_step"] if i + 1 < len(schedule) else segment["steps"]
        note = f"  # stopped at step {stop}" if stop != segment["steps"] else ""
        commands.append(" ".join(["lcla-pretrain-backbone", *flags]) + note)
    return commands


def probe_table(probe: dict[str, Any]) -> str:
    rows = [
        [r["room"], r["light"], r["labels"], r["frames"], fmt(r["chance"]), fmt(r["top1"]), fmt(r["baseline_top1"])]
        for r in probe.get("rows", [])
    ]
    return table(["room", "light", "labels", "frames", "chance", "top-1", "untrained top-1"], rows)


def backbone_card(directory: str | Path):
    """The ``ModelCard`` of the backbone checkpoint ``directory`` (``config.json`` + ``model.safetensors``)."""
    from huggingface_hub import ModelCard, ModelCardData

    directory = Path(directory)
    config = read_json(directory / "config.json", "backbone's transformers config.json")
    vision, text = config.get("vision_config", {}), config.get("text_config", {})
    extra = {p.name: json.loads(p.read_text()) for p in sorted(directory.glob("lcla_*.json"))}
    summary_path = directory / PRETRAIN_SUMMARY
    summary = read_json(summary_path, "lcla-pretrain-backbone summary") if summary_path.is_file() else {}
    probe_path = directory / PROBE_RESULTS
    probe = read_json(probe_path, "lcla-backbone-probe results") if probe_path.is_file() else {}
    name = directory.name
    is_tiny = name.startswith(TINY_NAME)
    data = ModelCardData(
        license=LICENSE,
        library_name="transformers",
        pipeline_tag="zero-shot-image-classification",
        tags=["lcla", config.get("model_type", "?"), "vision-language", "mujoco"],
        model_name=name,
    )
    values = {
        "name": name,
        "is_tiny": is_tiny,
        "model_type": config.get("model_type", "?"),
        "architectures": ", ".join(config.get("architectures", [])),
        "parameters": f"{safetensors_parameters(directory / 'model.safetensors'):,}",
        "vision_table": table(
            ["field", "value"],
            [
                [k, vision[k]]
                for k in ("hidden_size", "num_hidden_layers", "num_attention_heads", "image_size", "patch_size")
                if k in vision
            ],
        ),
        "text_table": table(
            ["field", "value"],
            [
                [k, text[k]]
                for k in (
                    "hidden_size",
                    "num_hidden_layers",
                    "num_attention_heads",
                    "vocab_size",
                    "max_position_embeddings",
                )
                if k in text
            ],
        ),
        "extra": {k: json.dumps(v, indent=2, default=str) for k, v in extra.items()},
        "pretrain_table": table(
            ["field", "value"], [[k, fmt(v, 4)] for k, v in summary.items() if not isinstance(v, dict | list)]
        )
        if summary
        else "",
        "pretrain_config": json.dumps(summary.get("config", {}), indent=2) if summary.get("config") else "",
        "pretrain_commands": pretrain_commands(summary),
        "probe_table": probe_table(probe) if probe else "",
        "probe_template": probe.get("template", "") if probe else "",
        "license": LICENSE,
        "paper": PAPER,
        "url": HOMEPAGE,
        "path": name if is_tiny else str(directory),
    }
    return ModelCard.from_template(data, template_str=template("backbone_card.md"), **values)


# ---------------------------------------------------------------------------------------------- policy
def pretrained_dir(path: str | Path) -> Path:
    """``path`` itself when it holds a policy ``config.json``; else an ``lcla-train`` output dir's last checkpoint."""
    path = Path(path)
    for candidate in (path, path / "pretrained_model", path / "checkpoints" / "last" / "pretrained_model"):
        if (candidate / "config.json").is_file():
            return candidate
    raise FileNotFoundError(
        f"{path}: no policy config.json here, in pretrained_model/ or in "
        "checkpoints/last/pretrained_model/; expected an lcla-train output"
    )


def _names_checkpoint(row: Any, directory: Path) -> bool:
    """Whether an ``lcla-eval`` main-table row was evaluated from the checkpoint ``directory``: its ``checkpoint``
    (the resolved ``pretrained_model``) or its ``source`` (the path as given, from the current directory)."""
    if not isinstance(row, dict):
        return False
    if row.get("checkpoint") and Path(str(row["checkpoint"])).resolve() == directory.resolve():
        return True
    try:
        return bool(row.get("source")) and pretrained_dir(str(row["source"])).resolve() == directory.resolve()
    except FileNotFoundError:  # "expert", or a checkpoint that is gone
        return False


def eval_rows(
    results: dict[str, Any], policy_type: str, path: Path, eval_json: Path | None = None
) -> dict[str, dict[str, Any]]:
    """``{protocol: row}`` of the checkpoint ``path`` in an ``lcla-eval`` main-suite ``results.json``: only a finished
    run (``complete: true``) and only rows that name this checkpoint (never a row of another checkpoint of the same
    type)."""
    where = f"eval_json: {eval_json}" if eval_json is not None else "eval_json"
    if not isinstance(results, dict) or "protocols" not in results:
        found = sorted(results) if isinstance(results, dict) else type(results).__name__
        raise ValueError(f"{where}: keys {found}; expected lcla-eval's results.json with a 'protocols' field")
    if results.get("suite", "main") != "main":
        raise ValueError(
            f"{where}: suite {results['suite']!r}; expected a main-suite results.json (lcla-eval --suite=main)"
        )
    if results.get("complete") is not True:
        raise ValueError(
            f"{where}: complete: {json.dumps(results.get('complete'))}; expected true (an interrupted "
            "lcla-eval run: finish it with the same flags and --resume=true)"
        )
    out = {}
    for protocol, rows in results["protocols"].items():
        match = [r for r in rows.values() if _names_checkpoint(r, path)]
        if match:
            out[protocol] = match[0]
    if not out:
        sources = sorted(
            {
                str(r.get("source"))
                for rows in results["protocols"].values()
                for r in rows.values()
                if isinstance(r, dict)
            }
        )
        raise ValueError(
            f"eval_json: no row for policy {policy_type!r} ({path}) in {eval_json or 'results.json'}: "
            f"its rows name {sources}; expected a row evaluated from this checkpoint"
        )
    return out


def policy_card(path: str | Path, eval_json: str | Path | None = None):
    """The ``ModelCard`` of a trained lcla policy; with ``eval_json`` its ``lcla-eval`` table as ``model-index``."""
    from huggingface_hub import EvalResult, ModelCard, ModelCardData

    directory = pretrained_dir(path)
    config = read_json(directory / "config.json", "policy config (lcla-train's pretrained_model/config.json)")
    policy_type = config.get("type")
    if policy_type not in POLICY_TYPES:
        raise ValueError(
            f"{directory / 'config.json'}: type: expected one of {list(POLICY_TYPES)}, found {policy_type!r}"
        )
    train_path = directory / "lcla_train_config.json"
    train = read_json(train_path, "lcla-train settings") if train_path.is_file() else {}
    rows: dict[str, dict[str, Any]] = {}
    eval_results: list = []
    if eval_json is not None:
        rows = eval_rows(read_json(Path(eval_json), "lcla-eval results.json"), policy_type, directory, Path(eval_json))
        for protocol, row in rows.items():
            for room in ("room_a", "room_b"):
                summary = row.get(room) or {}
                eval_results += [
                    EvalResult(
                        task_type="robotics",
                        task_name=f"Object navigation ({protocol} start)",
                        dataset_type=f"lcla/{room}",
                        dataset_name=f"lcla {room}",
                        metric_type=key,
                        metric_name=name,
                        metric_value=float(summary[key]),
                    )
                    for key, name in EVAL_METRICS
                    if key in summary
                ]
    skip = {
        "type",
        "backbone",
        "latent_dim",
        "expert_path",
        "expert_hash",
        "backbone_hash",
        "input_features",
        "output_features",
        "normalization_mapping",
    }
    data = ModelCardData(
        license=LICENSE,
        library_name="lerobot",
        pipeline_tag="robotics",
        tags=["lcla", "LeRobot", policy_type, "vision-language-navigation", "mujoco"],
        model_name=f"lcla-{policy_type}",
        eval_results=eval_results or None,
    )
    train_cfg = train.get("train", {})
    eval_table = (
        table(
            ["protocol", "room", "SR", "SPL", "collision", "inference ms (total)"],
            [
                [
                    protocol,
                    room,
                    fmt(row[room].get("success_rate")),
                    fmt(row[room].get("spl")),
                    fmt(row[room].get("collision_rate")),
                    fmt(row.get("inference_ms", {}).get("total", "--"), 2),
                ]
                for protocol, row in rows.items()
                for room in ("room_a", "room_b")
                if row.get(room)
            ],
        )
        if rows
        else ""
    )
    inference = {p: r.get("inference_ms") for p, r in rows.items() if r.get("inference_ms")}
    values = {
        "type": policy_type,
        "backbone": config.get("backbone"),
        "backbone_hash": config.get("backbone_hash"),
        "latent_dim": config.get("latent_dim"),
        "expert_path": config.get("expert_path") or "the shipped default expert",
        "expert_hash": config.get("expert_hash"),
        "parameters": f"{safetensors_parameters(directory / 'model.safetensors'):,}",
        "config_table": table(
            ["field", "value"], [[k, f"`{json.dumps(v)}`"] for k, v in config.items() if k not in skip]
        ),
        "train_json": json.dumps(train_cfg, indent=2, default=str) if train_cfg else "",
        "dataset_root": train_cfg.get("dataset", {}).get("root", "?") if train_cfg else "?",
        "validation": train.get("validation", {}),
        "eval_table": eval_table,
        "inference": json.dumps(inference, indent=2) if inference else "",
        "eval_json": str(eval_json) if eval_json else "",
        "license": LICENSE,
        "paper": PAPER,
        "url": HOMEPAGE,
    }
    return ModelCard.from_template(data, template_str=template("policy_card.md"), **values)
