"""``lcla-eval``: lcla policies (lclaa, pela, lcbc) and the privileged expert back in MuJoCo.

Room A (in distribution) and Room B (unseen), under the protocols ``paper`` (the appendix: fixed start,
yaw toward the goal +-0.5 rad) and ``random`` (the main text: a random clear start). Episode i of goal g
resets its env with seed ``seed + i`` and reads a prompt drawn from the room's prompt set with
``numpy.random.default_rng([seed, g, i])``. Writes, under ``output_dir/<suite>/``: ``episodes.jsonl`` (one
line per episode), ``results.json`` (aggregates, parameter counts, inference ms) and ``table.md`` (ours
beside the paper's).

    lcla-eval --policies='[expert,outputs/train/lclaa,outputs/train/pela,outputs/train/lcbc]'
    lcla-eval --policy.path=outputs/train/lclaa --rooms='[room_b]' --protocols='[paper,random]' --rerun=true
    lcla-eval --suite=robustness --policies='[outputs/train/lclaa]'
    lcla-eval --suite=noise
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from recorders.sim.config import LIGHT_LEVELS, EnvConfig

logger = logging.getLogger(__name__)

Suite = Literal["main", "latent-dim", "backbones", "robustness", "noise"]
Protocol = Literal["paper", "random"]
PROTOCOLS: dict[str, dict[str, Any]] = {
    "paper": {"start": "fixed", "start_yaw": "toward_goal"},  # App.: fixed start, yaw toward the goal +-0.5 rad
    "random": {"start": "random"},  # main text: "placed at a random pose" (clear, reachable, >= 2 m away)
}
EXPERT = "expert"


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
    env: EnvConfig = field(default_factory=lambda: EnvConfig(domain_randomization=False))  # the world's settings
    output_dir: Path = Path("outputs/eval")  # results go to output_dir/<suite>/
    noise_sigmas: list[float] = field(default_factory=lambda: [0.0, 1.0, 2.0, 3.0])  # noise suite: latent std
    rerun: bool = False  # also log rollouts (with LCLAA's attention) to output_dir/<suite>/eval.rrd
    rerun_episodes: int = 2  # episodes per policy and room written to the recording
    web: bool = False  # serve the recording in Rerun's web viewer
    web_host: str = "127.0.0.1"  # interface the web viewer and its gRPC server listen on (0.0.0.0: all)
    web_port: int = 9090  # HTTP port of the web viewer (its gRPC server takes the next one)
    progress: bool = True  # progress bars


# ---------------------------------------------------------------------------------------------- episodes
def protocol_env(env: EnvConfig, room: str, protocol: str, **overrides: Any) -> EnvConfig:
    if protocol not in PROTOCOLS:
        raise ValueError(f"protocols: expected entries of {list(PROTOCOLS)}, found {protocol!r}")
    return replace(env, room=room, **PROTOCOLS[protocol], **overrides)


def make_jobs(room: str, episodes_per_goal: int, seed: int, goals: list[str] | None = None,
              max_goals: int | None = None) -> list:
    """Every goal x ``episodes_per_goal`` episode of ``room``, with seeds and prompts (see the module doc)."""
    from recorders.episodes import EpisodeJob
    from recorders.prompts import room_prompt_set, sample_prompt
    from recorders.sim import load_room

    spec = load_room(room)
    prompts = room_prompt_set(spec)
    jobs = []
    unknown = sorted(set(goals or []) - set(spec.goal_names))
    if unknown:
        raise ValueError(f"goals: {unknown} are not goals of {room}; expected some of {list(spec.goal_names)}")
    for g, goal in enumerate(spec.goal_names[:max_goals]):
        if goals and goal not in goals:
            continue
        for i in range(episodes_per_goal):
            rng = np.random.default_rng([seed, g, i])
            jobs.append(EpisodeJob(goal=goal, seed=seed + i, prompt=sample_prompt(prompts, goal, rng), index=i))
    return jobs


def load_agent(path: str, device: str = "cpu", backbone: str | None = None):
    """``expert``, ``expert:<dir>``, an lcla policy checkpoint or a stock LeRobot one (``models.eval.stock``), as
    an agent for ``run_episodes``."""
    from .agents import PolicyAgent, StateAgent
    from .stock import StockPolicyAgent, is_stock_checkpoint

    if path == EXPERT or path.startswith(EXPERT + ":"):
        return StateAgent.expert(path.split(":", 1)[1] if ":" in path else None)
    if is_stock_checkpoint(path):
        return StockPolicyAgent.from_pretrained(path, device=device)
    return PolicyAgent.from_pretrained(path, device=device, backbone=backbone)


def exact_agent(agent: Any, env: EnvConfig, seed: int = 0) -> Any:
    """``agent`` wrapped to run every call on exactly ``EXACT_BATCH_ROWS`` rows (``--exact_batching``), after
    checking on its whole forward, with this machine's kernels, that a row's action then depends on nothing but
    the row; raises ``ValueError`` (one line) where it does not. Stock LeRobot agents play one episode at a
    time, so their episodes never depend on ``num_envs``: returned as they are."""
    from recorders.episodes import EXACT_BATCH_ROWS, FixedRowsAgent, Observation, rows_are_independent

    if getattr(agent, "one_episode_at_a_time", False):
        return agent
    rng = np.random.default_rng(seed)
    rows = min(4, EXACT_BATCH_ROWS)
    probe = Observation(images=rng.integers(0, 256, (rows, *env.image_size, 3), dtype=np.uint8),
                        prompts=[f"Go to the object number {i}." for i in range(rows)],
                        states=rng.standard_normal((rows, 159)).astype(np.float32))
    if not rows_are_independent(agent, probe, EXACT_BATCH_ROWS):
        raise ValueError(f"exact_batching: on this machine {agent.name}'s action for a row changes with its position "
                         f"or neighbours in a {EXACT_BATCH_ROWS}-row call (a kernel that mixes rows), so episodes "
                         "would depend on num_envs; run without --exact_batching (outcomes still agree)")
    logger.info("exact_batching: %s runs every call on %d rows (probed: a row's action depends on that row only)",
                agent.name, EXACT_BATCH_ROWS)
    agent.timer.__init__()  # the probe's calls are not evaluation steps
    return FixedRowsAgent(agent, EXACT_BATCH_ROWS)


def evaluate_agent(agent: Any, env: EnvConfig, episodes_per_goal: int, seed: int, num_envs: int,
                   trace_episodes: int = 0, progress: bool = False, goals: list[str] | None = None,
                   max_goals: int | None = None, workers: int = 1, renderers: str = "shared") -> dict[str, Any]:
    """Play ``agent`` in ``env.room``; ``{"summary", "per_goal", "records", "seconds", "episodes_per_s",
    "timings"}`` (``timings``: seconds per runner phase, ``recorders.episodes.PHASES``; ``renderers``: see
    ``recorders.episodes.run_episodes``)."""
    from recorders.episodes import run_episodes
    from recorders.expert.checkpoint import check_observation_env
    from recorders.expert.network import FrozenExpert
    from recorders.metrics import summarise

    if isinstance(getattr(agent, "model", None), FrozenExpert):  # StateAgent.expert: only in the world it knows
        check_observation_env(agent.model, env)
    jobs = make_jobs(env.room, episodes_per_goal, seed, goals, max_goals)
    traced = {(j.goal, j.index) for j in jobs[::max(1, episodes_per_goal)][:trace_episodes]}
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    if getattr(agent, "one_episode_at_a_time", False):  # stock LeRobot policies: per-episode state
        from .stock import run_one_at_a_time

        records = run_one_at_a_time(agent, jobs, env, trace=lambda j: (j.goal, j.index) in traced, progress=progress)
    else:
        records = run_episodes(agent, jobs, env, num_envs, trace=lambda j: (j.goal, j.index) in traced,
                               progress=progress, timings=timings, workers=workers,
                               renderers=renderers)
    seconds = time.perf_counter() - t0
    goals = list(dict.fromkeys(r["goal"] for r in records))
    return {"summary": summarise(records), "per_goal": {g: summarise([r for r in records if r["goal"] == g])
                                                        for g in goals},
            "records": records, "seconds": seconds, "episodes_per_s": len(records) / max(seconds, 1e-9),
            "timings": timings}


# ---------------------------------------------------------------------------------------------- outputs
class Outputs:
    """``episodes.jsonl`` appended per evaluation (nothing written is lost on interrupt), ``results.json`` and
    ``table.md`` rewritten whole (temp file, then rename) after each evaluation."""

    def __init__(self, directory: Path):
        directory.mkdir(parents=True, exist_ok=True)
        self.directory = directory
        self.episodes = directory / "episodes.jsonl"
        self.episodes.write_text("")
        self.results: dict[str, Any] = {}

    def add_episodes(self, context: dict[str, Any], records: list[dict[str, Any]]) -> None:
        with self.episodes.open("a") as f:
            for r in records:
                f.write(json.dumps({**context, **{k: v for k, v in r.items() if k != "trace"}}) + "\n")

    def write(self, name: str, text: str) -> Path:
        path = self.directory / name
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(text)
        tmp.replace(path)
        return path

    def save(self, table: str) -> None:
        self.write("results.json", json.dumps(self.results, indent=2) + "\n")
        self.write("table.md", table)


def _policy_paths(cfg: LclaEvalConfig) -> list[str]:
    return list(cfg.policies) or [cfg.policy.path]


def _check(cfg: LclaEvalConfig) -> None:
    from lcla_data.cli import check_choices

    check_choices(cfg)
    for p in cfg.protocols:
        if p not in PROTOCOLS:
            raise ValueError(f"protocols: expected entries of {list(PROTOCOLS)}, found {p!r}")
    if cfg.episodes_per_goal < 1 or cfg.num_envs < 1 or cfg.workers < 1:
        raise ValueError(f"episodes_per_goal, num_envs and workers: expected >= 1, found {cfg.episodes_per_goal}, "
                         f"{cfg.num_envs} and {cfg.workers}")


def _load(cfg: LclaEvalConfig, path: str) -> Any:
    agent = load_agent(path, cfg.policy.device, cfg.policy.backbone)
    return exact_agent(agent, cfg.env, cfg.seed) if cfg.exact_batching else agent


def _checkpoint_name(path: str) -> str:
    """The policy name ``load_agent(path)`` gives its agent (expert, lclaa, pela, lcbc, stock_<type>), from the
    checkpoint's config alone; the path itself where there is none."""
    from .stock import LCLA_TYPES, STOCK_PREFIX, checkpoint_type

    if path == EXPERT or path.startswith(EXPERT + ":"):
        return EXPERT
    policy_type = checkpoint_type(path)
    return path if policy_type is None else policy_type if policy_type in LCLA_TYPES else STOCK_PREFIX + policy_type


def _checkpoint_label(path: str) -> str:
    """A short readable name of a checkpoint path: its run directory (``outputs/train/lclaa_siglip2/checkpoints/
    last/pretrained_model`` -> ``lclaa_siglip2``)."""
    parts = [q for q in Path(path).parts if q not in ("pretrained_model", "last", "checkpoints") and not q.isdigit()]
    return parts[-1] if parts else path


def _row_keys(paths: list[str]) -> dict[str, str]:
    """Each checkpoint's row key: its policy name (``expert``, ``lclaa``, ``stock_act``, ...) where no other
    checkpoint of the run has that name, else ``<name>:<path>`` (two LCLAA checkpoints are two rows)."""
    names = {path: _checkpoint_name(path) for path in paths}
    counts: dict[str, int] = {}
    for name in names.values():
        counts[name] = counts.get(name, 0) + 1
    return {path: name if counts[name] == 1 else f"{name}:{path}" for path, name in names.items()}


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
    return {"source": path, "policy": agent.name, "label": label, "device": _agent_device(agent),
            "privileged_state": bool(getattr(agent, "reads_privileged_state", False))}


def _run_block(cfg: LclaEvalConfig, out: Outputs, agent: Any, env: EnvConfig, context: dict[str, Any],
               recorder: Any = None) -> dict[str, Any]:
    result = evaluate_agent(agent, env, cfg.episodes_per_goal, cfg.seed, cfg.num_envs,
                            cfg.rerun_episodes if recorder is not None else 0, cfg.progress, cfg.goals,
                            cfg.max_goals, cfg.workers)
    out.add_episodes(context, result["records"])
    if recorder is not None:
        recorder.log_rollouts(agent.name, env, [r for r in result["records"] if "trace" in r])
    s = result["summary"]
    logger.info("%s %s: SR %.3f SPL %.3f coll %.3f timeout %.3f (%d episodes, %.2f episodes/s)",
                agent.name, " ".join(f"{k}={v}" for k, v in context.items() if k != "policy"), s["success_rate"],
                s["spl"], s["collision_rate"], s["timeout_rate"], s["episodes"], result["episodes_per_s"])
    return result


def run_main(cfg: LclaEvalConfig, out: Outputs, recorder: Any = None) -> dict[str, Any]:
    """The main table: every policy in every room under every protocol."""
    from .tables import main_table

    tables = []
    per_protocol: dict[str, dict[str, Any]] = {}
    keys = _row_keys(_policy_paths(cfg))
    for path in _policy_paths(cfg):
        agent = _load(cfg, path)
        for protocol in cfg.protocols:
            row = per_protocol.setdefault(protocol, {}).setdefault(keys[path], _main_row(path, keys[path], agent))
            for room in cfg.rooms:
                env = protocol_env(cfg.env, room, protocol)
                result = _run_block(cfg, out, agent, env, {"policy": agent.name, "room": room, "protocol": protocol},
                                    recorder)
                row[room] = result["summary"]
                row.setdefault("per_goal", {})[room] = result["per_goal"]
                row.setdefault("episodes_per_s", {})[room] = result["episodes_per_s"]
            row["params"] = agent.parameter_counts()
            row["inference_ms"] = agent.timer.per_call_ms()
            row["inference_rows_per_call"] = agent.timer.rows / max(agent.timer.calls, 1)
        out.results = {"suite": "main", "episodes_per_goal": cfg.episodes_per_goal, "seed": cfg.seed,
                       "num_envs": cfg.num_envs, "protocols": per_protocol}
        tables = [main_table(rows, protocol) for protocol, rows in per_protocol.items()]
        out.save("\n".join(tables))
    return out.results


def run_latent_dim(cfg: LclaEvalConfig, out: Outputs, recorder: Any = None) -> dict[str, Any]:
    """LCLAA checkpoints at different d_z (each with its matching frozen head) in Room B."""
    from .tables import latent_dim_table

    per_protocol: dict[str, dict[int, Any]] = {}
    for path in _policy_paths(cfg):
        agent = _load(cfg, path)
        dz = int(getattr(getattr(agent, "policy", None), "config", None).latent_dim) if hasattr(agent, "policy") \
            else None
        if dz is None:
            raise ValueError(f"policies: {path!r} is not an LCLAA checkpoint; the latent-dim suite compares d_z")
        for protocol in cfg.protocols:
            env = protocol_env(cfg.env, "room_b", protocol)
            result = _run_block(cfg, out, agent, env, {"policy": agent.name, "latent_dim": dz, "room": "room_b",
                                                       "protocol": protocol}, recorder)
            per_protocol.setdefault(protocol, {})[dz] = result["summary"]
        out.results = {"suite": "latent-dim", "protocols": {p: {str(k): v for k, v in r.items()}
                                                            for p, r in per_protocol.items()}}
        out.save("\n".join(latent_dim_table(r, p) for p, r in per_protocol.items()))
    return out.results


def _conditions(suite: str) -> dict[str, dict[str, Any]]:
    if suite == "backbones":
        return {"default": {}}
    return {**{level: {"light_level": level} for level in LIGHT_LEVELS},
            "camera_-0.2": {"camera_height_offset": -0.2}, "camera_+0.2": {"camera_height_offset": 0.2}}


def run_robustness(cfg: LclaEvalConfig, out: Outputs, recorder: Any = None) -> dict[str, Any]:
    """LCLA checkpoints (one per backbone) in Room B: ``backbones`` at the default condition, ``robustness``
    under the five light levels and camera heights -0.2 / +0.2 m. Rows are keyed by checkpoint and labelled by
    their backbone's own identity (``Backbone.label``: a SigLIP2 checkpoint of ``model_type`` siglip is SigLIP2),
    so two checkpoints of one family are two rows. A checkpoint or backbone absent from disk is skipped with one
    line."""
    from models.backbones.base import BackboneError  # here: it imports torch (lcla-eval --help stays fast)

    from .agents import resolve_checkpoint
    from .tables import robustness_table

    per_protocol: dict[str, dict[str, Any]] = {}
    for path in _policy_paths(cfg):
        if path != EXPERT and not resolve_checkpoint(path).is_dir():
            logger.warning("skipping %s: no checkpoint on disk", path)
            continue
        try:
            agent = _load(cfg, path)
        except (OSError, BackboneError) as exc:  # the backbone snapshot it records is missing from disk
            logger.warning("skipping %s: %s", path, " ".join(str(exc).split()))
            continue
        if hasattr(agent, "policy") and hasattr(agent.policy, "backbone"):
            backbone = agent.policy.backbone  # rows keyed by checkpoint, labelled by the snapshot's own identity
            row = {"label": backbone.label, "identity": backbone.identity, "backbone": backbone.name_or_path}
        else:
            row = {"label": path, "identity": "privileged", "backbone": None}
        for protocol in cfg.protocols:
            for condition, overrides in _conditions(cfg.suite).items():
                env = protocol_env(cfg.env, "room_b", protocol, **overrides)
                result = _run_block(cfg, out, agent, env, {"policy": agent.name, "checkpoint": path,
                                                           "backbone": row["label"], "condition": condition,
                                                           "room": "room_b", "protocol": protocol}, recorder)
                entry = per_protocol.setdefault(protocol, {}).setdefault(path, {**row, "source": path,
                                                                                "conditions": {}})
                entry["conditions"][condition] = result["summary"]
        out.results = {"suite": cfg.suite, "protocols": per_protocol}
        out.save("\n".join(robustness_table(r, p) for p, r in per_protocol.items()))
    return out.results


def run_noise(cfg: LclaEvalConfig, out: Outputs, recorder: Any = None) -> dict[str, Any]:
    """The expert with N(0, sigma^2 I) added to its d_z = 256 latent before the frozen head, per room."""
    from lcla_data import schema
    from recorders.expert import load_expert
    from recorders.expert.analysis import noisy_latent_policy
    from recorders.expert.checkpoint import check_observation_env
    from recorders.expert.spec import PAPER_NOISE_SUCCESS_RATE

    from .agents import StateAgent
    from .tables import noise_table

    path = _policy_paths(cfg)[0]
    expert = load_expert(path.split(":", 1)[1] if path.startswith(EXPERT + ":") else None)
    check_observation_env(expert, cfg.env)
    tables, results = [], {}
    for protocol in cfg.protocols:
        for room in cfg.rooms:
            per_sigma = {}
            for sigma in cfg.noise_sigmas:
                rng = np.random.default_rng([cfg.seed, int(10 * sigma)])
                agent = StateAgent(noisy_latent_policy(expert, schema.DEFAULT_LATENT_DIM, sigma, rng),
                                   f"expert_noise{sigma:g}")
                env = protocol_env(cfg.env, room, protocol)
                result = _run_block(cfg, out, agent, env, {"policy": agent.name, "sigma": sigma, "room": room,
                                                           "protocol": protocol})
                per_sigma[sigma] = result["summary"]
            results.setdefault(protocol, {})[room] = {str(k): v for k, v in per_sigma.items()}
            tables.append(noise_table(per_sigma, f"{room}, protocol {protocol}", PAPER_NOISE_SUCCESS_RATE))
            out.results = {"suite": "noise", "latent_dim": schema.DEFAULT_LATENT_DIM, "protocols": results}
            out.save("\n".join(tables))
    return out.results


SUITES = {"main": run_main, "latent-dim": run_latent_dim, "backbones": run_robustness, "robustness": run_robustness,
          "noise": run_noise}


def run_eval(cfg: LclaEvalConfig) -> dict[str, Any]:
    """Run ``cfg.suite``; returns the aggregate results (also written under ``output_dir/<suite>/``)."""
    import torch

    _check(cfg)
    torch.set_num_threads(1)  # torch's spinning threads fight llvmpipe's render threads on a few cores
    out = Outputs(Path(cfg.output_dir) / cfg.suite)
    recorder = None
    if cfg.rerun or cfg.web:
        from .rerun_log import EvalRecorder

        recorder = EvalRecorder(out.directory / "eval.rrd")
    try:
        results = SUITES[cfg.suite](cfg, out, recorder)
    finally:
        if recorder is not None:
            recorder.close()
    logger.info("%s\nwrote %s, %s and %s", (out.directory / "table.md").read_text(), out.episodes,
                out.directory / "results.json", out.directory / "table.md")
    if recorder is not None:
        results["recordings"] = [str(f) for f in recorder.files]
        out.write("results.json", json.dumps(out.results, indent=2) + "\n")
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
