"""``lcla-eval``'s suites: ``main`` (the main table), ``latent-dim``, ``backbones`` / ``robustness`` (light levels and
camera heights) and ``noise`` (the expert's head under latent noise), each a function of the run's config, its
``Outputs`` and the checked policies (``SUITES``), and the rows they write (a checkpoint's label, device and
parameter counts)."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from lcla_data import schema
from recorders.expert.analysis import noisy_latent_policy
from recorders.expert.checkpoint_config import check_observation_env
from recorders.expert.spec import PAPER_NOISE_SUCCESS_RATE
from recorders.sim.config import LIGHT_LEVELS, EnvConfig

from .agents import StateAgent
from .checkpoints import CheckedPolicy
from .config import LclaEvalConfig
from .episodes import evaluate_agent, exact_agent, load_agent
from .jobs import make_jobs, protocol_env
from .outputs import Outputs
from .preflight import policy_paths
from .tables import PAPER_MAIN_TABLE, latent_dim_table, main_table, noise_table, robustness_table, stock_label

logger = logging.getLogger(__name__)


def _load(cfg: LclaEvalConfig, checked: CheckedPolicy) -> Any:
    agent = load_agent(checked.path, cfg.policy.device, cfg.policy.backbone, checked, cfg.fast_backbone)
    return exact_agent(agent, cfg.env, cfg.seed) if cfg.exact_batching else agent


# ---------------------------------------------------------------------------------------------- rows
def _checkpoint_label(path: str) -> str:
    """A short readable name of a checkpoint path: its run directory (``outputs/train/lclaa_siglip2/checkpoints/
    last/pretrained_model`` -> ``lclaa_siglip2``)."""
    parts = [q for q in Path(path).parts if q not in ("pretrained_model", "last", "checkpoints") and not q.isdigit()]
    return parts[-1] if parts else path


def _row_keys(checked: dict[str, CheckedPolicy]) -> dict[str, str]:
    """Each checkpoint's row key: its policy name (``expert``, ``lclaa``, ``stock_act``, ...) where no other
    checkpoint of the run has that name, else ``<name>:<path>`` (two LCLAA checkpoints are two rows)."""
    names = [c.name for c in checked.values()]
    return {path: c.name if names.count(c.name) == 1 else f"{c.name}:{path}" for path, c in checked.items()}


def _device_name(device: Any) -> str:
    """``cpu`` -> ``CPU``; ``cuda:0`` -> ``CUDA (<the GPU's name>)`` (the main table's title says where it timed)."""
    import torch

    device = torch.device(device)
    if device.type == "cuda" and torch.cuda.is_available():
        return f"CUDA ({torch.cuda.get_device_name(device)})"
    return device.type.upper()


def _agent_device(agent: Any) -> str:
    """Where ``agent`` runs its networks (the privileged expert: on the CPU)."""
    policy = getattr(agent, "policy", None)
    backbone = getattr(policy, "backbone", None)
    if backbone is not None:
        return _device_name(backbone.device)
    parameter = next(iter(policy.parameters()), None) if policy is not None else None
    return _device_name(parameter.device if parameter is not None else "cpu")


def _main_row(path: str, key: str, agent: Any) -> dict[str, Any]:
    """The fields of a main-table row that describe its checkpoint (``tables.row_label`` reads them)."""

    name = agent.name
    label = PAPER_MAIN_TABLE.get(name, {}).get("label") or stock_label(name) or name
    if key != name:  # shares its policy name with another checkpoint of the run
        label = f"{label} [{_checkpoint_label(path)}]"
    return {
        "source": path,
        "policy": agent.name,
        "label": label,
        "device": _agent_device(agent),
        "privileged_state": bool(getattr(agent, "reads_privileged_state", False)),
    }


# ---------------------------------------------------------------------------------------------- suites
def _run_block(
    cfg: LclaEvalConfig,
    out: Outputs,
    agent: Any,
    env: EnvConfig,
    context: dict[str, Any],
    recorder: Any = None,
    whole: bool = False,
) -> dict[str, Any]:
    """One room x protocol x condition of one agent: the episodes an interrupted run left (``whole``: all of them
    unless it finished the block), each written to ``episodes.jsonl`` as it ends."""
    done = out.finished(context)
    if (
        whole
        and done
        and len(done) < len(make_jobs(env.room, cfg.episodes_per_goal, cfg.seed, cfg.goals, cfg.max_goals))
    ):
        out.restart(context)
        done = {}
    with out.writer(context) as writer:
        result = evaluate_agent(
            agent,
            env,
            cfg.episodes_per_goal,
            cfg.seed,
            cfg.num_envs,
            cfg.rerun_episodes if recorder is not None else 0,
            cfg.progress,
            cfg.goals,
            cfg.max_goals,
            cfg.workers,
            done=done,
            on_record=writer,
            share=out.share,
        )
    if out.adopted:  # the merge of a distributed run: its tasks' lines, in this run's job order
        out.write_block(context, result["records"])
    if recorder is not None:
        recorder.log_rollouts(agent.name, env, [r for r in result["records"] if "trace" in r])
    s = result["summary"]
    speed = (
        f"{result['played']} played, {result['episodes_per_s']:.2f} episodes/s" if result["played"] else "all read back"
    )
    logger.info(
        "%s %s: SR %.3f SPL %.3f coll %.3f timeout %.3f (%d episodes, %s)",
        agent.name,
        " ".join(f"{k}={v}" for k, v in context.items() if k not in ("policy", "source")),
        s["success_rate"],
        s["spl"],
        s["collision_rate"],
        s["timeout_rate"],
        s["episodes"],
        speed,
    )
    return result


def run_main(
    cfg: LclaEvalConfig, out: Outputs, checked: dict[str, CheckedPolicy], recorder: Any = None
) -> dict[str, Any]:
    """The main table: every policy in every room under every protocol. On resume, a timing no episode of this run
    measured (a block read back whole) is the interrupted run's."""

    per_protocol: dict[str, dict[str, Any]] = {}
    keys = _row_keys(checked)
    for path, policy in checked.items():
        agent = _load(cfg, policy)
        key = keys[path]
        for protocol in cfg.protocols:
            before = out.previous.get("protocols", {}).get(protocol, {}).get(key, {})
            row = per_protocol.setdefault(protocol, {}).setdefault(key, _main_row(path, key, agent))
            row["checkpoint"] = str(policy.directory.resolve()) if policy.directory else None
            for room in cfg.rooms:
                env = protocol_env(cfg.env, room, protocol)
                result = _run_block(
                    cfg,
                    out,
                    agent,
                    env,
                    {"policy": agent.name, "source": path, "room": room, "protocol": protocol},
                    recorder,
                )
                row[room] = result["summary"]
                row.setdefault("per_goal", {})[room] = result["per_goal"]
                row.setdefault("episodes_per_s", {})[room] = (
                    result["episodes_per_s"] if result["played"] else before.get("episodes_per_s", {}).get(room)
                )
                row["params"] = agent.parameter_counts()
                measured = agent.timer.calls > 0
                row["inference_ms"] = agent.timer.per_call_ms() if measured else before.get("inference_ms")
                row["inference_rows_per_call"] = (
                    agent.timer.rows / agent.timer.calls if measured else before.get("inference_rows_per_call")
                )
                out.results = {
                    "suite": "main",
                    "episodes_per_goal": cfg.episodes_per_goal,
                    "seed": cfg.seed,
                    "num_envs": cfg.num_envs,
                    "protocols": per_protocol,
                }
                out.save("\n".join(main_table(rows, p) for p, rows in per_protocol.items()))
    return out.results


def run_latent_dim(
    cfg: LclaEvalConfig, out: Outputs, checked: dict[str, CheckedPolicy], recorder: Any = None
) -> dict[str, Any]:
    """LCLAA checkpoints at different d_z (each with its matching frozen head) in Room B."""

    per_protocol: dict[str, dict[int, Any]] = {}
    for path, policy in checked.items():
        agent = _load(cfg, policy)
        dz = int(policy.config.latent_dim)
        for protocol in cfg.protocols:
            env = protocol_env(cfg.env, "room_b", protocol)
            result = _run_block(
                cfg,
                out,
                agent,
                env,
                {"policy": agent.name, "source": path, "latent_dim": dz, "room": "room_b", "protocol": protocol},
                recorder,
            )
            per_protocol.setdefault(protocol, {})[dz] = result["summary"]
            out.results = {
                "suite": "latent-dim",
                "protocols": {p: {str(k): v for k, v in r.items()} for p, r in per_protocol.items()},
            }
            out.save("\n".join(latent_dim_table(r, p) for p, r in per_protocol.items()))
    return out.results


def _conditions(suite: str) -> dict[str, dict[str, Any]]:
    if suite == "backbones":
        return {"default": {}}
    return {
        **{level: {"light_level": level} for level in LIGHT_LEVELS},
        "camera_-0.2": {"camera_height_offset": -0.2},
        "camera_+0.2": {"camera_height_offset": 0.2},
    }


def run_robustness(
    cfg: LclaEvalConfig, out: Outputs, checked: dict[str, CheckedPolicy], recorder: Any = None
) -> dict[str, Any]:
    """LCLA checkpoints (one per backbone) in Room B: ``backbones`` at the default condition, ``robustness``
    under the five light levels and camera heights -0.2 / +0.2 m. Rows are keyed by checkpoint and labelled by
    their backbone's own identity (``Backbone.label``: a SigLIP2 checkpoint of ``model_type`` siglip is SigLIP2),
    so two checkpoints of one family are two rows. A checkpoint or backbone absent from disk is skipped with one
    line (``check_run``) and listed under ``skipped``."""
    from models.backbones.base import BackboneError  # lazy: torch (lcla-eval --help stays fast)

    per_protocol: dict[str, dict[str, Any]] = {}
    skipped = [p for p in policy_paths(cfg) if p not in checked]
    for path, policy in checked.items():
        try:
            agent = _load(cfg, policy)
        except (OSError, BackboneError) as exc:  # the backbone snapshot it records is missing or unreadable
            logger.warning("skipping %s: %s", path, " ".join(str(exc).split()))
            skipped.append(path)
            continue
        if hasattr(agent, "policy") and hasattr(agent.policy, "backbone"):
            backbone = agent.policy.backbone  # rows keyed by checkpoint, labelled by the snapshot's own identity
            row = {"label": backbone.label, "identity": backbone.identity, "backbone": backbone.name_or_path}
        else:
            row = {"label": path, "identity": "privileged", "backbone": None}
        for protocol in cfg.protocols:
            for condition, overrides in _conditions(cfg.suite).items():
                env = protocol_env(cfg.env, "room_b", protocol, **overrides)
                result = _run_block(
                    cfg,
                    out,
                    agent,
                    env,
                    {
                        "policy": agent.name,
                        "source": path,
                        "backbone": row["label"],
                        "condition": condition,
                        "room": "room_b",
                        "protocol": protocol,
                    },
                    recorder,
                )
                entry = per_protocol.setdefault(protocol, {}).setdefault(
                    path, {**row, "source": path, "conditions": {}}
                )
                entry["conditions"][condition] = result["summary"]
                out.results = {"suite": cfg.suite, "protocols": per_protocol, "skipped": skipped}
                out.save("\n".join(robustness_table(r, p) for p, r in per_protocol.items()))
    if not per_protocol:
        raise FileNotFoundError(
            f"policies: every one of {policy_paths(cfg)} was skipped (absent from disk); "
            "expected at least one checkpoint with its backbone"
        )
    return out.results


def run_noise(
    cfg: LclaEvalConfig, out: Outputs, checked: dict[str, CheckedPolicy], recorder: Any = None
) -> dict[str, Any]:
    """The expert with N(0, sigma^2 I) added to its d_z = 256 latent before the frozen head, per room. One noise
    generator per (room, protocol, sigma) block, drawn call by call: an interrupted block is played again whole."""
    from recorders.expert import load_expert  # lazy: torch

    (path,) = checked
    expert = load_expert(path.split(":", 1)[1] if ":" in path else None)
    check_observation_env(expert, cfg.env)
    tables, results = [], {}
    for protocol in cfg.protocols:
        for room in cfg.rooms:
            per_sigma = {}
            for sigma in cfg.noise_sigmas:
                rng = np.random.default_rng([cfg.seed, int(10 * sigma)])
                agent = StateAgent(
                    noisy_latent_policy(expert, schema.DEFAULT_LATENT_DIM, sigma, rng), f"expert_noise{sigma:g}"
                )
                env = protocol_env(cfg.env, room, protocol)
                result = _run_block(
                    cfg,
                    out,
                    agent,
                    env,
                    {"policy": agent.name, "source": path, "sigma": sigma, "room": room, "protocol": protocol},
                    whole=True,
                )
                per_sigma[sigma] = result["summary"]
            results.setdefault(protocol, {})[room] = {str(k): v for k, v in per_sigma.items()}
            tables.append(noise_table(per_sigma, f"{room}, protocol {protocol}", PAPER_NOISE_SUCCESS_RATE))
            out.results = {"suite": "noise", "latent_dim": schema.DEFAULT_LATENT_DIM, "protocols": results}
            out.save("\n".join(tables))
    return out.results


SUITES = {
    "main": run_main,
    "latent-dim": run_latent_dim,
    "backbones": run_robustness,
    "robustness": run_robustness,
    "noise": run_noise,
}
