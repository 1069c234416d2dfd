"""What an expert checkpoint's ``config.json`` says about the world its expert was trained in, and the checks
against it, without torch: ``OBSERVATION_FIELDS``, ``check_observation_env``, the ``--env.*`` flags of a checkpoint,
``ExpertCheckpointError`` and ``git_commit`` (what ``config.json`` records of the code). ``checkpoint`` (the weights,
torch) imports them from here and exports them too, so a command checks a checkpoint before it imports torch.
"""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lcla_data.files import read_json

from .spec import CONFIG_NAME, checkpoint_dir

if TYPE_CHECKING:
    from .network import FrozenExpert

# The EnvConfig fields that define what the expert's 159 inputs mean (and the dynamics behind its velocities): an
# expert acts only under the values in its config.json's env_config. Each maps to the value a checkpoint whose
# env_config lacks the field was trained under (the field's default before it existed, not today's default: expert
# v1's config.json predates physics, clip_obstacle_features, obstacle_order and path_hint, so those four are v1's
# world). A new observation field needs its entry here, with the value that reproduces the
# world before it. path_clearance and path_lookahead shape the hinted path and are compared only with a hint.
# (The first four are recorders.sim.config.V0_WORLD, not imported: this module does not import MuJoCo.)
OBSERVATION_FIELDS: dict[str, Any] = {
    "physics": "v0",
    "clip_obstacle_features": False,
    "obstacle_order": "xy",
    "path_hint": "none",
    "num_obstacle_clusters": 50,
    "obstacle_max_distance": 5.0,
    "path_clearance": 0.22,
    "path_lookahead": 0.45,
}


class ExpertCheckpointError(ValueError):
    """A checkpoint directory that is missing a field or does not match what the caller expects."""


def git_commit(cwd: Path | None = None) -> str:
    """The repository's HEAD commit (with ``+dirty`` when the tree has changes), or ``"unknown"``."""
    cwd = cwd or Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, timeout=5)
        dirty = subprocess.run(["git", "status", "--porcelain"], cwd=cwd, capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    if head.returncode != 0:
        return "unknown"
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def _trained_observation(config: dict[str, Any]) -> dict[str, Any] | None:
    """The checkpoint config's ``OBSERVATION_FIELDS`` values (the field's value before it existed where missing;
    without a path hint not the hinted path's shape), or ``None`` for a config without ``env_config``
    (``FrozenExpert.random``)."""
    trained = config.get("env_config")
    if not isinstance(trained, dict):
        return None
    fields = {name: trained.get(name, before) for name, before in OBSERVATION_FIELDS.items()}
    if fields["path_hint"] == "none":  # the hinted path's shape means nothing without the hint
        del fields["path_clearance"], fields["path_lookahead"]
    return fields


def _flags(values: dict[str, Any]) -> str:
    """``{field: value}`` as ``--env.<field> <value>`` flags (draccus reads booleans as ``true`` / ``false``)."""
    return " ".join(f"--env.{k} {str(v).lower() if isinstance(v, bool) else v}" for k, v in values.items())


def check_observation_env(expert: FrozenExpert, env: Any) -> None:
    """Raise ``ExpertCheckpointError`` naming the first ``OBSERVATION_FIELDS`` field where ``env`` (an ``EnvConfig``)
    differs from the env the expert was trained under (its observation would mean something else), with the flags
    of every differing field. An expert without ``env_config`` (a random one) passes."""
    trained = _trained_observation(expert.config)
    if trained is None:
        return
    differ = {name: expected for name, expected in trained.items() if getattr(env, name) != expected}
    if differ:
        name, expected = next(iter(differ.items()))
        source = expert.config.get("source", "expert")
        more = f" (and {len(differ) - 1} more field{'s' * (len(differ) > 2)})" if len(differ) > 1 else ""
        raise ExpertCheckpointError(
            f"{source}/{CONFIG_NAME}: field 'env_config.{name}' is {expected!r}, the env has {getattr(env, name)!r}"
            f"{more}; evaluate or record this expert with {_flags(differ)}"
        )


def observation_env_flags(directory: str | Path | None = None) -> str:
    """The ``--env.<field> <value>`` flags of checkpoint ``directory``'s ``OBSERVATION_FIELDS`` (for scripts;
    ``directory`` as ``load_expert`` takes it)."""
    return config_env_flags(
        read_json(checkpoint_dir(directory) / CONFIG_NAME, "expert checkpoint config", ExpertCheckpointError)
    )


def config_env_flags(config: dict[str, Any]) -> str:
    """The ``--env.<field> <value>`` flags of a checkpoint config's ``OBSERVATION_FIELDS`` ("" without env_config)."""
    return _flags(_trained_observation(config) or {})
