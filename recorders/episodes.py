"""The episode loop, and the runner: N envs stepping together, one batched policy call (one backbone call) per step.

``EpisodeRun`` is lcla's one episode loop: reset an env with the episode's seed and goal, step it, render its
camera after each step that does not end the episode, keep the final step's ``info``; ``outcome_name`` names how
it ended. ``run_episodes`` holds one per env slot and steps them in lockstep; ``lcla-record``'s rollouts
(``recorders.rollout``) play their episodes one at a time with it.

``run_episodes`` is the one lockstep loop of lcla: ``lcla-expert-eval`` (``recorders.expert.evaluate``) and
``lcla-eval`` (``models.eval``) both play their episodes with it.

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

Agents (``StateAgent`` here, ``models.eval.agents.PolicyAgent`` for image policies) see ``Observation``:
the rendered camera images (B, H, W, 3) uint8, the prompts,
and the privileged states (B, 159). Image policies never read the states; the runner hands them to the
agent's ``analyse`` hook only (LCLAA's ||z_hat - z||, for analysis).
"""

from __future__ import annotations

import functools
import logging
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol, get_args

import numpy as np

from recorders.metrics import episode_record
from recorders.sim.config import EnvConfig

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class EpisodeJob:
    """One evaluation episode: goal, env seed (start pose and yaw noise) and the prompt the policy reads."""

    goal: str
    seed: int
    prompt: str
    index: int = 0  # the episode's number within its goal


@dataclass
class Observation:
    images: np.ndarray | None  # (B, H, W, 3) uint8 ego camera, None for state agents
    prompts: list[str]
    states: np.ndarray  # (B, 159) privileged state: state agents act on it, image agents never read it


@dataclass
class StepTrace:
    """What the runner keeps of every step of an episode when asked to (``trace=True``)."""

    goal_position: np.ndarray | None = None  # the safe goal (x, y) the episode drives to
    pose: list[np.ndarray] = field(default_factory=list)  # (x, y, yaw)
    action: list[np.ndarray] = field(default_factory=list)
    image: list[np.ndarray] = field(default_factory=list)
    extras: list[dict[str, np.ndarray]] = field(default_factory=list)  # agent analysis: alpha, latent error


class Agent(Protocol):
    name: str
    uses_images: bool

    def reset(self) -> None: ...

    def act(self, obs: Observation) -> np.ndarray: ...  # (B, 2) actions in [-1, 1]

    def analyse(self, obs: Observation) -> list[dict[str, np.ndarray]]: ...  # per row, after act


OUTCOME_FIELDS = ("goal", "seed", "prompt", "episode_steps", "is_success", "collision", "timeout")


def outcome_name(info: Mapping[str, Any]) -> str:
    """How a finished episode ended, one of ``lcla_data.schema.OUTCOMES``: ``"success"``, else ``"collision"``,
    else ``"timeout"``, from its final ``info`` (or its record: the same keys, 0/1)."""
    if info.get("is_success"):
        return "success"
    return "collision" if info.get("collision") else "timeout"


def outcome(record: dict[str, Any]) -> tuple:
    """What must not depend on N: the job and how its episode ended. Path lengths are bit-identical too when
    every agent call has the same row count (``FixedRowsAgent``, ``lcla-eval --exact_batching``); otherwise the
    BLAS picks another kernel for a small GEMM than for a large one, actions differ by ~1e-8 and paths by up
    to a few %."""
    return tuple(record[k] for k in OUTCOME_FIELDS)


Renderers = Literal["shared", "per_worker"]  # run_episodes(renderers=): one EgoRenderer for all workers, or one each
PHASES = ("setup", "reset", "act", "step", "render", "other")  # where a run's seconds go (run_episodes(timings=))


class EpisodeRun:
    """One episode of one env, stepped by whoever holds it: the episode loop ``run_episodes`` and the recorder share.

    Built, it resets ``env`` with the episode's ``seed`` and ``goal`` (``mj_resetData`` and a reseeded generator, so
    the episode depends on them only; ``goal=None``: the env draws one from its generator); ``state`` is then the
    latest observation and ``image`` its camera frame (``render()``, when given: ``env.render`` or a shared
    ``EgoRenderer``'s draw of ``env``). ``step(action)`` steps the env, keeps the step's ``reward`` (the env's, or
    its wrapper's: the planner's demonstrations discount the training objective's) and returns whether the episode
    ended; a step that does not end it renders the next frame, and the one that does leaves ``info``, the final
    step's (``is_success``, ``collision``, ``timeout``, ``path_length``, ...: ``outcome_name``,
    ``recorders.metrics.episode_record``). ``timings``, when given, gains the seconds of each step under ``"step"``
    and of each frame after a step under ``"render"`` (``PHASES``)."""

    def __init__(
        self,
        env: Any,
        seed: int,
        goal: str | None,
        render: Callable[[], np.ndarray] | None = None,
        timings: dict[str, float] | None = None,
    ):
        self.env, self._render, self._timings = env, render, timings
        self.state, self.reset_info = env.reset(seed=seed, options={"goal": goal})
        self.image = render() if render is not None else None
        self.reward = 0.0  # the latest step's
        self.info: dict[str, Any] | None = None  # the final step's, once the episode has ended

    @property
    def done(self) -> bool:
        return self.info is not None

    def step(self, action: np.ndarray) -> bool:
        """Step with ``action``; True when this step ended the episode (success, collision or timeout)."""
        clock, timings = time.perf_counter, self._timings
        t0 = clock()
        self.state, self.reward, terminated, truncated, info = self.env.step(action)
        t1 = clock()
        if timings is not None:
            timings["step"] += t1 - t0
        if terminated or truncated:
            self.info = info
            return True
        if self._render is not None:
            self.image = self._render()
            if timings is not None:
                timings["render"] += clock() - t1
        return False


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


class EgoRenderer:
    """One offscreen renderer for every env of one ``EnvConfig``: one GL context and one upload of the room's
    meshes and textures (a ``mujoco.Renderer`` costs about 0.3 s to create on llvmpipe), where each env's
    own ``env.render()`` would create its own.

    ``render(env, out)`` rebuilds the scene from *that env's* model and data (``mjv_updateScene``) before
    drawing its ego camera, so per-episode light levels, camera heights and object colours are the env's own;
    the pixels equal ``env.render()``'s (tested). Valid for envs compiled from the same MJCF only (the
    uploaded assets are the first env's): ``make_envs`` gives such a set.

    ``shared=True``: ``render`` may be called from several threads (``run_episodes(workers=...)``): one at a
    time under a lock, the GL context made current for the call and released after it (an EGL context is
    current in one thread at a time). One context for all threads by default: a second context costs its
    0.2-0.3 s and a second set of llvmpipe rasteriser threads (``run_episodes(renderers="per_worker")`` makes one
    per worker thread, current in that thread, no lock: docs/eval.md measures both)."""

    def __init__(self, env: Any, shared: bool = False):
        import sys
        import threading

        import mujoco

        self._mujoco = mujoco
        height, width = env.config.image_size
        self._renderer = mujoco.Renderer(env.model, height, width)
        self._option = mujoco.MjvOption()
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = env.scene.camera
        self.shape = (height, width, 3)
        # mujoco.Renderer's EGL context, released after each shared render (other backends rebind per call).
        context = getattr(self._renderer, "_gl_context", None)
        egl = sys.modules.get("mujoco.egl")
        self._context = context if shared and egl is not None and isinstance(context, egl.GLContext) else None
        self._lock = threading.Lock() if shared else None
        if self._context is not None:
            self._release()

    def _release(self) -> None:
        """Leave no GL context current in this thread (so that another thread may make it current)."""
        from mujoco.egl import EGL, EGL_DISPLAY

        EGL.eglMakeCurrent(EGL_DISPLAY, EGL.EGL_NO_SURFACE, EGL.EGL_NO_SURFACE, EGL.EGL_NO_CONTEXT)

    def render(self, env: Any, out: np.ndarray | None = None) -> np.ndarray:
        """``env``'s ego camera image, (H, W, 3) uint8, written into ``out`` when given."""
        if self._lock is None:
            return self._draw(env, out)
        with self._lock:
            try:
                return self._draw(env, out)
            finally:
                if self._context is not None:
                    self._release()

    def _draw(self, env: Any, out: np.ndarray | None) -> np.ndarray:
        mj = self._mujoco
        mj.mjv_updateScene(
            env.model, env.data, self._option, None, self._camera, mj.mjtCatBit.mjCAT_ALL, self._renderer.scene
        )
        return self._renderer.render(out=out)

    def close(self) -> None:
        self._renderer.close()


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


STAGES = ("backbone", "adapter", "head")


class StageTimer:
    """Accumulated seconds per inference stage and the number of calls (batched steps) and rows (env steps)."""

    def __init__(self) -> None:
        self.seconds = dict.fromkeys(STAGES, 0.0)
        self.calls = 0
        self.rows = 0

    def per_call_ms(self) -> dict[str, float]:
        n = max(self.calls, 1)
        out = {k: 1e3 * v / n for k, v in self.seconds.items()}
        out["total"] = sum(out.values())
        return out


# ``lcla-eval --exact_batching``: every agent call runs on exactly this many rows (the live envs' rows, then
# copies of the first to fill the chunk; more live rows split into chunks of it), so a row's GEMMs, convolutions
# and attention always see the same shapes and kernels, on any CPU and BLAS, whatever num_envs or workers is.
EXACT_BATCH_ROWS = 8


class FixedRowsAgent:
    """``agent`` called on chunks of exactly ``rows`` rows: ``act`` pads the observation with copies of its first
    row and drops the padding's actions; ``analyse`` returns the rows of the same padded calls.

    Why: a BLAS library picks its kernel (blocking, vector width, reduction order) from the matrix shapes, so a
    row rounds differently alone than inside a batch of 4 (actions differ by ~1e-8, paths by up to a few %). With
    the shapes fixed, the only thing that changes between ``num_envs`` is the row's position and its neighbours,
    which a row-wise operator never reads (``rows_are_independent`` probes exactly this on the whole forward).
    The cost is the padding: at ``num_envs`` = ``rows`` none, at one env ``rows`` x the per-row work."""

    def __init__(self, agent: Any, rows: int = EXACT_BATCH_ROWS):
        if rows < 1:
            raise ValueError(f"rows: expected >= 1, found {rows}")
        self.agent, self.rows = agent, rows
        self._analysis: dict[int, list[dict[str, np.ndarray]]] = {}  # per thread: the latest call's rows

    def __getattr__(self, name: str) -> Any:  # name, uses_images, timer, parameter_counts, model, ...
        return getattr(self.agent, name)

    def chunks(self, obs: Observation) -> list[tuple[Observation, int]]:
        """(observation of exactly ``rows`` rows, how many of them are live) per chunk of ``obs``."""
        out = []
        for start in range(0, len(obs.prompts), self.rows):
            live = min(self.rows, len(obs.prompts) - start)
            pick = np.arange(start, start + self.rows)
            pick[live:] = start  # the chunk's first row fills the rest
            out.append(
                (
                    Observation(
                        images=None if obs.images is None else obs.images[pick],
                        prompts=[obs.prompts[i] for i in pick],
                        states=obs.states[pick],
                    ),
                    live,
                )
            )
        return out

    def act(self, obs: Observation) -> np.ndarray:
        import threading

        actions, analysis = [], []
        for chunk, live in self.chunks(obs):
            actions.append(np.asarray(self.agent.act(chunk))[:live])
            analysis += self.agent.analyse(chunk)[:live]
        self._analysis[threading.get_ident()] = analysis
        return np.concatenate(actions)

    def analyse(self, obs: Observation) -> list[dict[str, np.ndarray]]:
        import threading

        return self._analysis.pop(threading.get_ident())


def rows_are_independent(agent: Any, obs: Observation, rows: int = EXACT_BATCH_ROWS) -> bool:
    """Whether ``agent``'s actions for a row are the same bits wherever the row sits in a call of ``rows`` rows and
    whatever its neighbours are (``obs`` needs at least 2 rows): what ``FixedRowsAgent`` relies on. Checked on
    the agent's whole forward (backbone, text, adapter, head), not on one layer."""
    n = len(obs.prompts)
    if not 2 <= n <= rows:
        raise ValueError(f"obs: expected 2 to {rows} rows to compare, found {n}")

    def call(order: np.ndarray) -> np.ndarray:
        pick = np.resize(order, rows)
        chunk = Observation(
            images=None if obs.images is None else obs.images[pick],
            prompts=[obs.prompts[i] for i in pick],
            states=obs.states[pick],
        )
        return np.asarray(agent.act(chunk))

    base = call(np.arange(n))  # row i at position i
    shifted = call(np.roll(np.arange(n), 1))  # row i at position i + 1 (the last row first): other neighbours
    alone = call(np.zeros(1, int))  # row 0 beside copies of itself only
    return bool(
        np.array_equal(base[: n - 1], shifted[1:n])
        and np.array_equal(base[n - 1], shifted[0])
        and np.array_equal(base[0], alone[0])
    )


class StateAgent:
    """A policy on the privileged 159-d state: the expert (the paper's upper bound), or any
    ``(N, 159) -> (N, 2)`` function (the scripted baseline, the expert with a perturbed latent)."""

    uses_images = False

    def __init__(self, fn: Callable[[np.ndarray], np.ndarray], name: str, parameters: int = 0):
        self.fn, self.name, self.parameters = fn, name, parameters
        self.timer = StageTimer()

    @classmethod
    def expert(cls, checkpoint: str | Path | None = None) -> StateAgent:
        from recorders.expert import load_expert

        expert = load_expert(checkpoint)
        agent = cls(expert.act, "expert", sum(p.numel() for p in expert.actor.parameters()))
        agent.model = expert
        return agent

    def reset(self) -> None:
        pass

    def act(self, obs: Observation) -> np.ndarray:
        t0 = time.perf_counter()
        action = self.fn(obs.states)
        self.timer.seconds["head"] += time.perf_counter() - t0
        self.timer.calls += 1
        self.timer.rows += len(obs.states)
        return action

    def analyse(self, obs: Observation) -> list[dict[str, np.ndarray]]:
        return [{} for _ in obs.prompts]

    def parameter_counts(self) -> dict[str, int]:
        return {"adapter": self.parameters, "backbone": 0, "total": self.parameters}
