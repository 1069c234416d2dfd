"""The runner: N envs stepping together, one batched policy call (one backbone call) per step.

``run_episodes`` is the one lockstep loop of lcla: ``lcla-expert-eval`` (``recorders.expert.evaluate``) and
``lcla-eval`` (``models.eval``) both play their episodes with it; each env slot holds one
``recorders.episodes.EpisodeRun``, the one episode loop.

``run_episodes(agent, jobs, env_config, num_envs)`` plays every ``EpisodeJob`` (goal, seed, prompt)
and returns one record per job, in job order. ``num_envs=1`` is the one-env loop; with N envs the
active episodes' observations are stacked and the agent is called once on the batch. Each episode
resets its env with its own seed (``mj_resetData`` plus a reseeded generator), so an episode's
outcome depends on its job only, not on N or on which env plays it (to float rounding of the agent's
batched GEMMs: see ``outcome``).

What a step costs and why the runner looks the way it does (``tests/benchmarks/test_bench_eval.py`` prints
the split): one ``EgoRenderer`` (one GL context, 0.3 s to create on llvmpipe, where every env used to
create its own) draws every env's camera straight into one frame buffer, the envs after the first are deep
copies of it (``make_envs``), and everything runs in this process. At N = 8 with lcla-tiny the agent's batched call
is ~70% of a step and llvmpipe's rasterisation ~20-30%: moving physics and rendering to worker processes
(gymnasium's ``AsyncVectorEnv``) can hide at most that, costs ~1 s per worker to start, and gains
nothing while the machine's cores are busy. What uses a second core instead: ``workers=2``, two threads each
stepping half the envs in lockstep (the agent's operators, ``mj_step`` and the renderer release the GIL), so one
half's agent call overlaps the other half's rendering, physics or agent call; torch's own intra-op threads
(``torch.set_num_threads(2)``) spin against other processes on a shared machine and ran 5-20x slower there.

Agents: ``recorders.agents``.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

import numpy as np

from recorders.agents import Agent, Observation
from recorders.ego_renderer import EgoRenderer
from recorders.episodes import EpisodeJob, EpisodeRun
from recorders.metrics import episode_record
from recorders.sim.config import EnvConfig


@dataclass
class StepTrace:
    """What the runner keeps of every step of an episode when asked to (``trace=True``)."""

    goal_position: np.ndarray | None = None  # the safe goal (x, y) the episode drives to
    pose: list[np.ndarray] = field(default_factory=list)  # (x, y, yaw)
    action: list[np.ndarray] = field(default_factory=list)
    image: list[np.ndarray] = field(default_factory=list)
    extras: list[dict[str, np.ndarray]] = field(default_factory=list)  # agent analysis: alpha, latent error


Renderers = Literal["shared", "per_worker"]  # run_episodes(renderers=): one EgoRenderer for all workers, or one each
PHASES = ("setup", "reset", "act", "step", "render", "other")  # where a run's seconds go (run_episodes(timings=))


def make_envs(env_config: EnvConfig, count: int) -> list[Any]:
    """``count`` envs of ``env_config``: the first built from its MJCF, the others deep copies of it.

    A copy is the same env (compiled model, occupancy map, geodesic graph) without recompiling its MJCF:
    10-20 ms instead of 25-60 ms per env once the process has built the room (~2 MB more memory each, as the
    copy owns its map and graph where fresh envs share the in-memory caches). Every episode resets its env
    with its own seed (``mj_resetData``, a reseeded generator, the appearance restored from the spec), so a
    copy plays an episode exactly as a freshly built env does (tested)."""
    import copy

    from recorders.sim import make_env

    first = make_env(env_config)
    return [first] + [copy.deepcopy(first) for _ in range(count - 1)]


def run_episodes(
    agent: Agent,
    jobs: Sequence[EpisodeJob],
    env_config: EnvConfig,
    num_envs: int = 8,
    trace: Callable[[EpisodeJob], bool] | None = None,
    progress: bool = False,
    timings: dict[str, float] | None = None,
    workers: int = 1,
    renderers: Renderers = "shared",
    on_record: Callable[[int, dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Play every job with ``num_envs`` envs in lockstep; one record per job, in job order.

    A record holds the job (goal, seed, prompt, index), the metric fields of ``recorders.metrics`` and,
    for jobs where ``trace(job)`` is true, a ``StepTrace`` under ``"trace"``. ``timings``, when given, is
    filled with the seconds spent per phase (``PHASES``: building the envs and the renderer, episode resets
    with their first image, the agent's calls, physics steps, rendering, the rest).

    The same code runs for every N: envs from ``make_envs``, images from one ``EgoRenderer`` written straight
    into a (N, H, W, 3) frame buffer, one ``agent.act`` per step on the active rows.

    ``workers`` > 1 (for an agent with ``thread_safe = True``) splits the envs into that many groups, each
    stepped in lockstep by its own thread (one ``EgoRenderer`` shared under a lock), all taking the next job
    from one queue: torch's operators, ``mj_step`` and the renderer release the GIL, so
    one group's agent call runs on one core while another group's physics, rendering or agent call runs on the
    other, with no intra-op thread pool spinning. Per-phase ``timings`` are then summed over the workers
    (thread seconds, not wall seconds). An episode's outcome does not depend on which group plays it.
    ``renderers="per_worker"`` gives each worker thread its own ``EgoRenderer`` instead, created (its GL context
    current in that thread, no lock) and closed by the worker itself, so two groups render at the same time
    (the same pixels; each context costs its ~0.2 s setup, paid in parallel).

    ``on_record(position, record)``, when given, is called as each episode ends (``position``: the job's index in
    ``jobs``; from the thread that played it, in the order episodes end): ``lcla-eval`` writes each one as it comes."""
    if num_envs < 1:
        raise ValueError(f"num_envs: expected >= 1, found {num_envs}")
    if workers < 1:
        raise ValueError(f"workers: expected >= 1, found {workers}")
    if renderers not in get_args(Renderers):
        raise ValueError(f"renderers: expected one of {list(get_args(Renderers))}, found {renderers!r}")
    clock = time.perf_counter
    t_start = clock()
    jobs = list(jobs)
    envs = make_envs(env_config, max(1, min(num_envs, len(jobs))))
    workers = min(workers, len(envs)) if getattr(agent, "thread_safe", False) else 1
    records: list[dict[str, Any] | None] = [None] * len(jobs)
    bar = None
    if progress:
        import sys

        from tqdm import tqdm

        bar = tqdm(
            total=len(jobs),
            desc=f"eval {agent.name} {env_config.room}",
            unit="ep",
            mininterval=0.5 if sys.stderr.isatty() else 30,
        )
    queue = _JobQueue(len(jobs))
    groups = [envs[w::workers] for w in range(workers)]
    spent = [dict.fromkeys(PHASES, 0.0) for _ in groups]
    own = renderers == "per_worker" and workers > 1 and agent.uses_images  # each worker builds its own renderer
    renderer = EgoRenderer(envs[0], shared=workers > 1) if agent.uses_images and not own else None
    spent[0]["setup"] = clock() - t_start
    agent.reset()

    def play(w: int) -> None:
        if not own:
            _play_group(agent, jobs, groups[w], renderer, queue, records, trace, bar, spent[w], on_record)
            return
        t0 = clock()
        mine = EgoRenderer(groups[w][0])  # its GL context is current in this thread only
        spent[w]["setup"] += clock() - t0
        try:
            _play_group(agent, jobs, groups[w], mine, queue, records, trace, bar, spent[w], on_record)
        finally:
            mine.close()

    try:
        if workers == 1:
            play(0)
        else:
            from concurrent.futures import ThreadPoolExecutor

            with ThreadPoolExecutor(workers, thread_name_prefix="lcla-envs") as pool:
                futures = [pool.submit(play, w) for w in range(workers)]
                try:
                    for future in futures:
                        future.result()
                finally:
                    queue.close()  # a failed group stops the others at their next episode
    finally:
        if bar is not None:
            bar.close()
        if renderer is not None:
            renderer.close()
        for env in envs:
            env.close()
    if timings is not None:
        total = {k: sum(s[k] for s in spent) for k in PHASES}
        total["other"] = max(0.0, clock() - t_start - sum(total.values())) if workers == 1 else 0.0
        for key, value in total.items():
            timings[key] = timings.get(key, 0.0) + value
    return [r for r in records if r is not None]


class _JobQueue:
    """The job indices in order, handed out one at a time to whichever env group asks first (thread safe)."""

    def __init__(self, count: int):
        import threading

        self._next, self._count, self._lock = 0, count, threading.Lock()

    def pop(self) -> int | None:
        with self._lock:
            if self._next >= self._count:
                return None
            self._next += 1
            return self._next - 1

    def close(self) -> None:
        with self._lock:
            self._next = self._count


def _play_group(
    agent: Agent,
    jobs: list[EpisodeJob],
    envs: list[Any],
    renderer: EgoRenderer | None,
    queue: _JobQueue,
    records: list[dict[str, Any] | None],
    trace: Callable[[EpisodeJob], bool] | None,
    bar: Any,
    spent: dict[str, float],
    on_record: Callable[[int, dict[str, Any]], None] | None = None,
) -> None:
    """One lockstep loop over ``envs`` until ``queue`` runs dry: ``run_episodes``' body, per worker."""
    clock = time.perf_counter
    frames = np.zeros((len(envs), *renderer.shape), np.uint8) if renderer is not None else None
    # Per env slot: the job index it plays, its episode, latest state and trace (its latest image is frames[k]).
    slot_job: list[int | None] = [None] * len(envs)
    runs: list[EpisodeRun | None] = [None] * len(envs)
    states = np.zeros((len(envs), envs[0].observation_space.shape[0]), np.float32)
    traces: list[StepTrace | None] = [None] * len(envs)

    def launch(k: int) -> None:
        t0 = clock()
        j = queue.pop()
        slot_job[k] = j
        if j is not None:
            job = jobs[j]
            draw = functools.partial(renderer.render, envs[k], frames[k]) if renderer is not None else None
            runs[k] = EpisodeRun(envs[k], job.seed, job.goal, draw, spent)
            states[k] = runs[k].state
            traces[k] = StepTrace(envs[k].goal_position.copy()) if trace is not None and trace(job) else None
        spent["reset"] += clock() - t0

    for k in range(len(envs)):
        launch(k)
    while any(j is not None for j in slot_job):
        active = [k for k, j in enumerate(slot_job) if j is not None]
        obs = Observation(
            images=frames[active] if frames is not None else None,  # a copy: traces may keep rows
            prompts=[jobs[slot_job[k]].prompt for k in active],
            states=states[active],
        )
        t0 = clock()
        actions = np.asarray(agent.act(obs), np.float32).reshape(len(active), 2)
        extras = agent.analyse(obs) if any(traces[k] is not None for k in active) else None
        spent["act"] += clock() - t0
        for row, k in enumerate(active):
            run, tr = runs[k], traces[k]
            if tr is not None:
                tr.pose.append(run.env.robot_pose())
                tr.action.append(actions[row].copy())
                if obs.images is not None:
                    tr.image.append(obs.images[row])
                tr.extras.append(extras[row] if extras else {})
            ended = run.step(actions[row])
            states[k] = run.state
            if ended:
                job = jobs[slot_job[k]]
                record: dict[str, Any] = {
                    "goal": job.goal,
                    "index": job.index,
                    "seed": job.seed,
                    "prompt": job.prompt,
                    **episode_record(run.info),
                }
                if tr is not None:
                    record["trace"] = tr
                records[slot_job[k]] = record
                if on_record is not None:
                    on_record(slot_job[k], record)
                if bar is not None:
                    bar.update(1)
                launch(k)
