"""One agent's episodes in one room: ``load_agent`` (an expert, lcla or stock LeRobot checkpoint as an agent),
``exact_agent`` (``--exact_batching``: every call on a fixed number of rows, after probing that a row's action depends
on that row only) and ``evaluate_agent`` (its jobs played by the lockstep runner, or one at a time for a stock
policy, and summarised; resumable from the episodes an interrupted run finished)."""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

from recorders.agents import EXACT_BATCH_ROWS, FixedRowsAgent, Observation, rows_are_independent
from recorders.expert.checkpoint_config import check_observation_env
from recorders.metrics import summarise
from recorders.runner import run_episodes
from recorders.sim.config import EnvConfig

from .agents import PolicyAgent, StateAgent
from .checkpoints import CheckedPolicy, check_policy
from .jobs import make_jobs
from .stock import StockPolicyAgent, run_one_at_a_time

logger = logging.getLogger(__name__)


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
    from recorders.expert.network import FrozenExpert  # lazy: torch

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
