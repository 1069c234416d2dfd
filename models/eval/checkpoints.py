"""What ``lcla-eval`` checks of a policy before it plays an episode (``check_policy``), so that a bad path, config,
weights file or processor pipeline ends the run in one line before the first episode, not after hours.

For a checkpoint (an lcla policy or a stock LeRobot one):

* ``config.json``: valid JSON; ``type`` one of lcla's (lclaa, pela, lcbc) or a registered LeRobot type; parsed by
  that type's own config class (draccus, as lerobot loads it), an invalid field named with the file;
* every ``*.safetensors`` file of the directory complete (``lcla_data.files.check_safetensors``);
* lcla: the backbone it records (or ``--policy.backbone``) on disk, its weights complete too;
* stock: the processor pipelines (``policy_preprocessor.json``, ``policy_postprocessor.json``). lerobot builds
  each step from its ``registry_name`` or imports any ``module.Class`` a step's ``class`` names, so a crafted
  checkpoint could run any importable callable: only steps registered in lerobot's ``ProcessorStepRegistry``
  (lerobot's own and any lcla registers) are allowed, and state files must be safetensors files beside the JSON.

``expert`` and ``expert:<dir>``: the expert checkpoint's weights complete, then the expert loaded (small).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from lcla_data.files import check_safetensors, read_json
from models.policy_types import POLICY_TYPES
from models.shipped import policy_dir
from recorders.expert.checkpoint_config import ExpertCheckpointError, check_observation_env
from recorders.expert.spec import WEIGHTS_NAME, checkpoint_dir

logger = logging.getLogger(__name__)

EXPERT = "expert"
LCLA_TYPES = POLICY_TYPES  # lcla's policy types; any other registered LeRobot type is a stock policy
STOCK_PREFIX = "stock_"  # agent names (and main-table keys) of stock policies: stock_act, stock_diffusion
PROCESSOR_FILES = ("policy_preprocessor.json", "policy_postprocessor.json")  # lerobot's default pipeline names
PolicyKind = Literal["expert", "lcla", "stock"]


@dataclass(frozen=True)
class CheckedPolicy:
    """A policy path that passed ``check_policy``: what to load and the agent name its episodes will carry."""

    path: str  # as given (the results' "source")
    kind: PolicyKind
    name: str  # the agent's name: expert, lclaa, pela, lcbc, stock_<type>
    directory: Path | None = None  # the pretrained_model directory (None for the shipped default expert)
    config: Any = None  # the parsed lerobot PreTrainedConfig (lcla and stock checkpoints)


def resolve_checkpoint(path: str | Path) -> Path:
    """A ``pretrained_model`` directory as given, its parent, an ``lcla-train`` output directory (its last
    checkpoint), or a shipped policy's name (``models.shipped``: ``lclaa-results``, ...)."""
    path = policy_dir(path)
    if (path / "config.json").is_file():
        return path
    for candidate in (path / "pretrained_model", path / "checkpoints" / "last" / "pretrained_model"):
        if candidate.is_dir():
            return candidate
    return path


def is_expert(path: str) -> bool:
    return path == EXPERT or path.startswith(EXPERT + ":")


def check_policy(path: str, device: str = "cpu", backbone: str | None = None) -> CheckedPolicy:
    """``path`` checked as the module docstring says; raises a one-line ``OSError`` (missing) or ``ValueError``."""
    if is_expert(path):
        return _check_expert(path)
    directory = resolve_checkpoint(path)
    config_file = directory / "config.json"
    if not config_file.is_file():
        raise FileNotFoundError(
            f"{path}: no config.json; expected a policy checkpoint (a pretrained_model directory, "
            "its parent or an lcla-train / lerobot-train output directory)"
        )
    raw = read_json(config_file, "policy's config.json")
    policy_type = raw.get("type") if isinstance(raw, dict) else None
    kind: PolicyKind = "lcla" if policy_type in LCLA_TYPES else "stock"
    if kind == "stock" and policy_type not in _stock_types():
        raise ValueError(
            f"{config_file}: type: expected {', '.join(LCLA_TYPES)} or a stock LeRobot type (act, "
            f"diffusion, ...), found {policy_type!r}"
        )
    if not (directory / "model.safetensors").is_file():
        raise FileNotFoundError(f"{directory / 'model.safetensors'}: missing; expected the policy's weights")
    for weights in sorted(directory.glob("*.safetensors")):
        check_safetensors(weights)
    if kind == "stock":
        check_processors(directory)
    config = _parse_config(
        directory,
        config_file,
        [f"--device={device}"] + ([f"--backbone={backbone}"] if backbone and kind == "lcla" else []),
    )
    if kind == "lcla":
        _check_backbone(str(config.backbone), config_file)
    return CheckedPolicy(path, kind, policy_type if kind == "lcla" else STOCK_PREFIX + policy_type, directory, config)


def _check_expert(path: str) -> CheckedPolicy:
    from recorders.expert import load_expert  # lazy: torch

    name = path.split(":", 1)[1] if ":" in path else None
    directory = checkpoint_dir(name)
    if (directory / WEIGHTS_NAME).is_file():
        check_safetensors(directory / WEIGHTS_NAME)
    load_expert(name)  # config, architecture and tensor shapes (milliseconds: a small MLP)
    return CheckedPolicy(path, "expert", EXPERT, directory if name else None)


def check_expert_world(checked: CheckedPolicy, env: Any) -> None:
    """The expert of ``checked`` acts only in the world it was trained in: ``env`` must match its physics and
    observation flags (``recorders.expert.checkpoint.check_observation_env``, one line naming the flags). An lcla
    checkpoint's expert (``expert_path``) likewise: its latents and actions were that expert's, in its world."""
    from recorders.expert import load_expert  # lazy: torch

    if checked.kind == "lcla":  # aligned to (or cloned from) its expert's actions in that expert's world
        try:
            check_observation_env(load_expert(checked.config.expert_path), env)
        except ExpertCheckpointError as exc:
            raise ExpertCheckpointError(f"{checked.path}: its expert {exc}") from None
        return
    check_observation_env(load_expert(checked.path.split(":", 1)[1] if ":" in checked.path else None), env)


def _stock_types() -> set[str]:
    import lerobot.policies  # noqa: F401  (registers every LeRobot policy type and its processor steps)
    from lerobot.configs import PreTrainedConfig

    return set(PreTrainedConfig.get_known_choices())


def _parse_config(directory: Path, config_file: Path, overrides: list[str]) -> Any:
    """The checkpoint's ``PreTrainedConfig`` as lerobot's loaders parse it; an invalid field in one line naming the
    file (draccus wraps the config's own error in "Couldn't instantiate class ...")."""
    from draccus.utils import DraccusException
    from lerobot.configs import PreTrainedConfig

    import models.policies  # noqa: F401  # lazy: lerobot (registers lcla's policy types)

    try:
        return PreTrainedConfig.from_pretrained(directory, cli_overrides=overrides)
    except (DraccusException, ValueError, TypeError, KeyError) as exc:
        causes = [exc]
        while causes[-1].__cause__ is not None and len(causes) < 10:
            causes.append(causes[-1].__cause__)
        reason = " ".join(str(causes[-1]).split()) or type(causes[-1]).__name__
        raise ValueError(f"{config_file}: {reason}; expected a config its policy type accepts") from exc


def _check_backbone(backbone: str, config_file: Path) -> None:
    """The backbone an lcla checkpoint runs on, on disk with complete weights (absent: ``FileNotFoundError``)."""
    from models.backbones.base import BackboneError  # lazy: torch
    from models.backbones.loading import resolve_snapshot  # lazy: torch

    try:
        snapshot = resolve_snapshot(backbone)
    except BackboneError as exc:
        raise FileNotFoundError(f"{config_file}: backbone: {exc}") from exc
    for weights in sorted(snapshot.glob("*.safetensors")):
        check_safetensors(weights)


def registered_steps() -> tuple[set[str], set[str]]:
    """(registry names, ``module.Class`` paths) of every processor step registered with lerobot (after importing
    lerobot's policies and lcla's)."""
    from lerobot.processor import ProcessorStepRegistry

    import models.policies  # noqa: F401  # lazy: lerobot (lcla's own steps, where it registers any)

    _stock_types()
    classes = [ProcessorStepRegistry.get(name) for name in ProcessorStepRegistry.list()]
    return set(ProcessorStepRegistry.list()), {f"{c.__module__}.{c.__qualname__}" for c in classes}


def check_processors(directory: Path) -> None:
    """Every step of the stock checkpoint's processor pipelines is a registered LeRobot step and its state file a
    complete safetensors file beside the JSON; raises one line naming the file and step otherwise, before anything
    of the pipeline is imported or built."""
    names, classes = registered_steps()
    for file_name in PROCESSOR_FILES:
        path = directory / file_name
        pipeline = read_json(path, "LeRobot processor pipeline (lerobot-train writes it beside the weights)")
        steps = pipeline.get("steps") if isinstance(pipeline, dict) else None
        if not isinstance(steps, list):
            raise ValueError(f"{path}: steps: found {type(steps).__name__}; expected a list of processor steps")
        for i, step in enumerate(steps):
            where = f"{path}: steps[{i}]"
            if not isinstance(step, dict):
                raise ValueError(f"{where}: found {type(step).__name__}; expected a step object")
            if "registry_name" in step:
                if step["registry_name"] not in names:
                    raise ValueError(
                        f"{where}: registry_name {step['registry_name']!r} is not a registered LeRobot "
                        "processor step; expected one of lerobot's ProcessorStepRegistry"
                    )
            elif step.get("class") not in classes:
                raise ValueError(
                    f"{where}: class {step.get('class')!r} is not a registered LeRobot processor step; "
                    "expected a registry_name of lerobot's ProcessorStepRegistry (refused before import)"
                )
            state = step.get("state_file")
            if state is not None:
                if not isinstance(state, str) or Path(state).name != state or not state.endswith(".safetensors"):
                    raise ValueError(
                        f"{where}: state_file {state!r}; expected a .safetensors file name beside {file_name}"
                    )
                check_safetensors(directory / state)
