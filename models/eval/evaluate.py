"""``lcla-eval``: lcla policies (lclaa, pela, lcbc) and the privileged expert back in MuJoCo.

Room A (in distribution) and Room B (unseen), under the protocols ``paper`` (the appendix: fixed start,
yaw toward the goal +-0.5 rad) and ``random`` (the main text: a random clear start). Episode i of goal g
resets its env with seed ``seed + i`` and reads a prompt drawn from the room's prompt set with
``numpy.random.default_rng([seed, g, i])``. Writes, under ``output_dir/<suite>/``: ``episodes.jsonl`` (one
line per episode, written as each ends), ``results.json`` (aggregates, parameter counts, inference ms; ``complete``)
and ``table.md`` (ours beside the paper's), beside ``eval_config.json`` (the settings). Every policy, room and flag is
checked before the first episode (``models.eval.checkpoints``); an existing run is never overwritten, and
``--resume=true`` continues it where it stopped (``models.eval.outputs``).

    lcla-eval --policies='[expert,outputs/train/lclaa,outputs/train/pela,outputs/train/lcbc]'
    lcla-eval --policy.path=outputs/train/lclaa --rooms='[room_b]' --protocols='[paper,random]' --rerun=true
    lcla-eval --suite=robustness --policies='[outputs/train/lclaa]'
    lcla-eval --suite=noise
    lcla-eval --policies='[expert,outputs/train/lclaa]' --resume=true     # after a kill: plays the episodes left
    lcla-eval --policies='[expert]' --executor.tasks=72 --executor.type=slurm   # engine tasks, merged (docs/scaling.md)

With ``--executor.tasks`` above 1 or a cluster executor the episodes are played by engine tasks and merged into the
``results.json`` of a one-process run (``models.eval.distributed``).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from lcla_data.engine import ExecutorConfig
from recorders.metrics import summarise
from recorders.runner import run_episodes
from recorders.sim.config import LIGHT_LEVELS, EnvConfig

from .agents import PolicyAgent, StateAgent
from .checkpoints import EXPERT, CheckedPolicy, check_policy
from .distributed import run_distributed
from .jobs import PROTOCOLS, Protocol, make_jobs, protocol_env
from .outputs import Outputs, config_record
from .preflight import check_flags, check_run, policy_paths, uses_engine
from .stock import StockPolicyAgent, run_one_at_a_time

__all__ = [
    "EXPERT",
    "PROTOCOLS",
    "SUITES",
    "EvalPolicyConfig",
    "LclaEvalConfig",
    "Protocol",
    "evaluate_agent",
    "exact_agent",
    "load_agent",
    "main",
    "make_jobs",
    "protocol_env",
    "run_eval",
]

logger = logging.getLogger(__name__)

Suite = Literal["main", "latent-dim", "backbones", "robustness", "noise"]


@dataclass
class EvalPolicyConfig:
    path: str = EXPERT  # "expert" (shipped), "expert:<dir>", an lcla or stock LeRobot (act, ...) checkpoint / train dir
    device: str = "cpu"  # torch device of the policy and its backbone
    backbone: str | None = None  # load the policy over this backbone instead of the one it records


@dataclass
class LclaEvalConfig:
    """``lcla-eval`` settings. Most often changed: ``policies`` / ``policy.path``, ``rooms``, ``protocols``,
    ``episodes_per_goal``, ``suite``."""

    suite: Suite = "main"  # which experiment: main table, latent-dim, backbones, robustness, noise
    policy: EvalPolicyConfig = field(default_factory=EvalPolicyConfig)  # one policy (--policy.path), like lerobot
    policies: list[str] = field(default_factory=list)  # several policies (paths or "expert"); overrides policy.path
    rooms: list[str] = field(default_factory=lambda: ["room_a", "room_b"])  # rooms to evaluate in
    protocols: list[str] = field(default_factory=lambda: ["paper"])  # start protocols: paper and/or random
    episodes_per_goal: int = 30  # episodes per goal object (paper: 30)
    goals: list[str] | None = None  # evaluate these goals only (None: every goal of the room)
    max_goals: int | None = None  # evaluate the room's first max_goals goals only (None: all; quick runs)
    seed: int = 10_000  # episode i of every goal uses env seed seed + i
    num_envs: int = 8  # envs stepping together (one batched backbone call per step)
    workers: int = 2  # threads stepping the envs in that many lockstep groups (one core each; 1: one loop)
    exact_batching: bool = False  # every policy call on exactly 8 rows: bit-identical episodes for any num_envs/workers
    fast_backbone: bool = True  # backbone layers in faster forms, equal to float rounding; false: transformers' own
    env: EnvConfig = field(default_factory=lambda: EnvConfig(domain_randomization=False))  # the world's settings
    output_dir: Path = Path("outputs/eval")  # results go to output_dir/<suite>/
    noise_sigmas: list[float] = field(default_factory=lambda: [0.0, 1.0, 2.0, 3.0])  # noise suite: latent std
    rerun: bool = False  # also log rollouts (with LCLAA's attention) to output_dir/<suite>/eval.rrd
    rerun_episodes: int = 2  # episodes per policy and room written to the recording
    web: bool = False  # serve the recording in Rerun's web viewer
    web_host: str = "127.0.0.1"  # interface the web viewer and its gRPC server listen on (0.0.0.0: all)
    web_port: int = 9090  # HTTP port of the web viewer (its gRPC server takes the next one)
    progress: bool = True  # progress bars
    resume: bool = False  # continue the interrupted run in output_dir/<suite>/ (same settings): skip finished episodes
    # where the episodes are played: --executor.tasks N > 1 or a cluster (slurm, ray) cuts the run into N engine
    # tasks of (policy, room, protocol, goal) job groups, merged into one results.json (models.eval.distributed)
    executor: ExecutorConfig = field(default_factory=ExecutorConfig)


# ---------------------------------------------------------------------------------------------- episodes
def load_agent(
    path: str,
    device: str = "cpu",
    backbone: str | None = None,
    checked: CheckedPolicy | None = None,
    fast_backbone: bool = True,
):
    """``expert``, ``expert:<dir>``, an lcla policy checkpoint or a stock LeRobot one (``models.eval.stock``), as
    an agent for ``run_episodes``, after ``models.eval.checkpoints.check_policy`` (or the result it gave);
    ``fast_backbone`` as ``PolicyAgent``'s (lcla policies only: a stock one runs lerobot's own path)."""
    checked = checked or check_policy(path, device, backbone)
    if checked.kind == "expert":
        return StateAgent.expert(path.split(":", 1)[1] if ":" in path else None)
    if checked.kind == "stock":
        return StockPolicyAgent.from_pretrained(path, device=device, checked=checked)
    return PolicyAgent.from_pretrained(
        path, device=device, backbone=backbone, checked=checked, fast_backbone=fast_backbone
    )


def exact_agent(agent: Any, env: EnvConfig, seed: int = 0) -> Any:
    """``agent`` wrapped to run every call on exactly ``EXACT_BATCH_ROWS`` rows (``--exact_batching``), after
    checking on its whole forward, with this machine's kernels, that a row's action then depends on nothing but
    the row; raises ``ValueError`` (one line) where it does not. Stock LeRobot agents play one episode at a
    time, so their episodes never depend on ``num_envs``: returned as they are."""
    from recorders.agents import EXACT_BATCH_ROWS, FixedRowsAgent, Observation, rows_are_independent

    if getattr(agent, "one_episode_at_a_time", False):
        return agent
    rng = np.random.default_rng(seed)
    rows = min(4, EXACT_BATCH_ROWS)
    probe = Observation(
        images=rng.integers(0, 256, (rows, *env.image_size, 3), dtype=np.uint8),
        prompts=[f"Go to the object number {i}." for i in range(rows)],
        states=rng.standard_normal((rows, 159)).astype(np.float32),
    )
    if not rows_are_independent(agent, probe, EXACT_BATCH_ROWS):
        raise ValueError(
            f"exact_batching: on this machine {agent.name}'s action for a row changes with its position "
            f"or neighbours in a {EXACT_BATCH_ROWS}-row call (a kernel that mixes rows), so episodes "
            "would depend on num_envs; run without --exact_batching (outcomes still agree)"
        )
    logger.info(
        "exact_batching: %s runs every call on %d rows (probed: a row's action depends on that row only)",
        agent.name,
        EXACT_BATCH_ROWS,
    )
    agent.timer.__init__()  # the probe's calls are not evaluation steps
    return FixedRowsAgent(agent, EXACT_BATCH_ROWS)


def evaluate_agent(
    agent: Any,
    env: EnvConfig,
    episodes_per_goal: int,
    seed: int,
    num_envs: int,
    trace_episodes: int = 0,
    progress: bool = False,
    goals: list[str] | None = None,
    max_goals: int | None = None,
    workers: int = 1,
    renderers: str = "shared",
    done: dict[tuple[str, int], dict[str, Any]] | None = None,
    on_record: Any = None,
    share: Any = None,
) -> dict[str, Any]:
    """Play ``agent`` in ``env.room``; ``{"summary", "per_goal", "records", "seconds", "episodes_per_s", "played",
    "timings"}`` (``timings``: seconds per runner phase, ``recorders.runner.PHASES``; ``renderers``: see
    ``recorders.runner.run_episodes``). ``done``: records of jobs finished by an interrupted run, by (goal,
    index): not played again, but summarised with the rest (``records`` in job order). ``on_record(position,
    record)`` is called as each episode played ends (position in the jobs played). Seconds and episodes/s are
    those of the episodes played (``episodes_per_s`` None when none was). ``share`` (a task of a distributed run,
    ``models.eval.distributed.JobShare``): play only its jobs; ``records`` then holds those only."""
    from recorders.expert.checkpoint import check_observation_env  # torch: kept inside the command
    from recorders.expert.network import FrozenExpert

    if isinstance(getattr(agent, "model", None), FrozenExpert):  # StateAgent.expert: only in the world it knows
        check_observation_env(agent.model, env)
    jobs = make_jobs(env.room, episodes_per_goal, seed, goals, max_goals)
    done = done or {}
    for job in jobs:
        old = done.get((job.goal, job.index))
        if old is not None and (old["seed"], old["prompt"]) != (job.seed, job.prompt):
            raise ValueError(
                f"episodes.jsonl: the finished episode {job.goal} #{job.index} has seed {old['seed']} "
                f"and prompt {old['prompt']!r}; expected this run's job (seed {job.seed}, prompt "
                f"{job.prompt!r})"
            )
    mine = share.take(jobs) if share is not None else None
    pending = [j for j in jobs if (j.goal, j.index) not in done and (mine is None or (j.goal, j.index) in mine)]
    traced = {(j.goal, j.index) for j in jobs[:: max(1, episodes_per_goal)][:trace_episodes]}
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    if not pending:
        played = []
    elif getattr(agent, "one_episode_at_a_time", False):  # stock LeRobot policies: per-episode state
        played = run_one_at_a_time(
            agent, pending, env, trace=lambda j: (j.goal, j.index) in traced, progress=progress, on_record=on_record
        )
    else:
        played = run_episodes(
            agent,
            pending,
            env,
            num_envs,
            trace=lambda j: (j.goal, j.index) in traced,
            progress=progress,
            timings=timings,
            workers=workers,
            renderers=renderers,
            on_record=on_record,
        )
    seconds = time.perf_counter() - t0
    by_job = {**done, **{(r["goal"], r["index"]): r for r in played}}
    records = [by_job[(j.goal, j.index)] for j in jobs if mine is None or (j.goal, j.index) in by_job]
    goals = list(dict.fromkeys(r["goal"] for r in records))
    return {
        "summary": summarise(records),
        "per_goal": {g: summarise([r for r in records if r["goal"] == g]) for g in goals},
        "records": records,
        "seconds": seconds,
        "played": len(played),
        "episodes_per_s": len(played) / max(seconds, 1e-9) if played else None,
        "timings": timings,
    }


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
    from .tables import PAPER_MAIN_TABLE, stock_label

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
    from .tables import main_table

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
    from .tables import latent_dim_table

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
    from models.backbones.base import BackboneError  # here: it imports torch (lcla-eval --help stays fast)

    from .tables import robustness_table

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
    from lcla_data import schema
    from recorders.expert import load_expert
    from recorders.expert.analysis import noisy_latent_policy
    from recorders.expert.checkpoint import check_observation_env
    from recorders.expert.spec import PAPER_NOISE_SUCCESS_RATE

    from .tables import noise_table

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


def run_eval(cfg: LclaEvalConfig) -> dict[str, Any]:
    """Run ``cfg.suite``; returns the aggregate results (also written under ``output_dir/<suite>/``). Everything is
    checked before anything is written: the flags, the output directory (new or empty, or ``resume`` with the
    same settings), every policy, room and goal. ``resume`` on a finished run returns its stored results."""
    check_flags(cfg)
    out = Outputs(Path(cfg.output_dir) / cfg.suite, config_record(cfg), cfg.resume)
    if out.complete:
        logger.info("%s: this run finished already; its stored results (nothing played)", out.directory)
        return out.previous
    if out.done and (cfg.rerun or cfg.web):
        raise ValueError(
            f"rerun: a resumed run records only the episodes it plays, so {out.directory}'s recording "
            "would lose the others; expected --rerun=false --web=false with --resume=true"
        )
    checked = check_run(cfg)
    if uses_engine(cfg):  # engine tasks and their merge (models.eval.distributed)
        return run_distributed(cfg, out, SUITES[cfg.suite]) or {}
    import torch

    torch.set_num_threads(1)  # torch's spinning threads fight llvmpipe's render threads on a few cores
    out.open()
    recorder = None
    if cfg.rerun or cfg.web:
        from .rerun_log import EvalRecorder

        recorder = EvalRecorder(out.directory / "eval.rrd")
    try:
        results = SUITES[cfg.suite](cfg, out, checked, recorder)
    finally:
        if recorder is not None:
            recorder.close()
    if recorder is not None:
        results["recordings"] = [str(f) for f in recorder.files]
    out.finish()
    logger.info(
        "%s\nwrote %s, %s and %s",
        (out.directory / "table.md").read_text(),
        out.episodes,
        out.directory / "results.json",
        out.directory / "table.md",
    )
    return results


def _eval_command(cfg: LclaEvalConfig) -> None:
    results = run_eval(cfg)
    if cfg.web and results.get("recordings"):
        from lcla_data.browse import serve_web

        serve_web([Path(p) for p in results["recordings"]], cfg.web_host, cfg.web_port)


def main(argv: list[str] | None = None) -> None:
    from lcla_data.cli import run_cli

    run_cli("eval", LclaEvalConfig, _eval_command, argv)


if __name__ == "__main__":
    main()
