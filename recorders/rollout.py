"""Expert rollouts for ``lcla-record``: one episode as stacked arrays, simulated in the recording
process or in a producer process that runs ahead of the LeRobot writer. Each episode is played by
``recorders.episodes.EpisodeRun``, the episode loop the evaluators' lockstep runner steps too, and ends with its
``outcome_name``.

MuJoCo's renderer holds the GIL and its EGL context is bound to one thread, so simulation and
LeRobot's writer only overlap in separate processes. With ``pipeline=True`` a spawned producer
simulates episodes ``first_attempt, first_attempt + 1, ...`` and hands them over a queue of two;
the recorder decides what to keep. Episode content depends only on its attempt index (seed, goal and
prompt are derived from it), so both modes write identical datasets.

With ``keep="success"`` an episode is played first without the camera and only a successful one is
rendered, by a replay of its executed actions (``Roller.episode``): with expert v1 (the default then) ~60% of the
attempted episodes are discarded, and rendering is ~80% of a simulated frame's cost.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from lcla_data import schema
from recorders.episodes import EpisodeRun, outcome_name
from recorders.expert.checkpoint_config import check_observation_env
from recorders.prompts import room_prompt_set, sample_prompt
from recorders.sim import make_env

# What executes the actions of an on-policy recording (``record_dataset(driver=...)``): (image (H, W, 3) uint8, task,
# privileged state (159,), the expert's action (2,)) -> the action executed; the frame keeps the expert's labels.
Driver = Callable[[np.ndarray, str, np.ndarray, np.ndarray], np.ndarray]

QUEUE_EPISODES = 2  # episodes simulated ahead of the writer (memory: ~22 MB per 150 frames at 224x224)


@dataclass
class Episode:
    attempt: int
    seed: int
    goal: str
    task: str
    outcome: int  # index into schema.OUTCOMES
    path_length: float
    shortest_path_length: float
    frames: dict[str, np.ndarray]  # feature key -> (N, ...) arrays, images (N, H, W, 3) uint8

    @property
    def num_frames(self) -> int:
        return len(self.frames[schema.STATE])


def load_expert_for(cfg: Any):
    """``cfg.expert`` (or a random expert), checked against ``cfg.env`` when it has one: an ``ExpertCheckpointError``
    naming the observation field (``checkpoint.OBSERVATION_FIELDS``) the env sets otherwise than the expert's."""
    from recorders.expert import FrozenExpert, load_expert  # lazy: torch

    if cfg.random_expert_seed is not None:
        return FrozenExpert.random(seed=cfg.random_expert_seed)
    expert = load_expert(cfg.expert)
    if getattr(cfg, "env", None) is not None:
        check_observation_env(expert, cfg.env)
    return expert


class Roller:
    """Simulates shard ``shard``'s episodes with the frozen expert (see ``recorders.record`` for seeds)."""

    def __init__(self, cfg: Any, shard: int, driver: Driver | None = None):
        import torch

        torch.set_num_threads(1)  # batch-1 MLP per step: extra threads only contend with the simulator
        self.cfg, self.shard, self.driver = cfg, shard, driver
        self.expert = load_expert_for(cfg)
        self.env = make_env(cfg.env)
        self.prompts = room_prompt_set(self.env.spec_room)
        self.goals = self.env.spec_room.goal_names

    def episode(self, attempt: int) -> Episode:
        """Attempt ``attempt`` of this shard. With ``keep="success"`` the episode is first played without the
        camera (physics and the expert only); only a successful one is played again, rendered, with the same
        executed actions (``_replay``). Rendering reads the simulation and never changes it, so the replay
        passes through bit-identical states (checked), and the episode written is the one a single rendered
        pass gives; a discarded episode never pays for its images (rendering is ~80% of a simulated frame)."""

        cfg, n_shards = self.cfg, self.cfg.num_workers
        seed = cfg.seed + attempt * n_shards + self.shard
        goal = self.goals[(attempt * n_shards + self.shard) % len(self.goals)]
        rng = np.random.default_rng([cfg.seed, seed, 7])  # prompt choice and exploration noise
        task = sample_prompt(self.prompts, goal, rng)
        render = cfg.keep != "success" or self.driver is not None
        episode, executed = self._play(attempt, seed, goal, task, rng, render)
        if not render and episode.outcome == schema.OUTCOMES.index("success"):
            self._replay(episode, executed)
        return episode

    def _play(
        self, attempt: int, seed: int, goal: str, task: str, rng: np.random.Generator, render: bool
    ) -> tuple[Episode, np.ndarray]:
        """Play one episode with the expert; the camera (and depth) only when ``render``. Returns it and the
        actions executed (noise included)."""
        cfg, env, expert, tap = self.cfg, self.env, self.expert, schema.DEFAULT_LATENT_DIM
        run = EpisodeRun(env, seed, goal, env.render if render else None)
        info = run.reset_info
        states, proprioception, images, poses, actions, depths, executed = [], [], [], [], [], [], []
        latents: dict[int, list[np.ndarray]] = {d: [] for d in schema.LATENT_DIMS}
        while True:
            state = np.asarray(run.state, np.float32)
            taps = expert.encode_all(state)
            action = np.asarray(expert.act_from_latent(taps[tap], tap), np.float32)
            states.append(state)
            proprioception.append(env.proprioception())
            if render:
                images.append(run.image)
                if cfg.depth:
                    depths.append(schema.encode_depth(env.render_depth()))
            poses.append(env.robot_pose())
            actions.append(action)
            for d in schema.LATENT_DIMS:
                latents[d].append(taps[d])
            if self.driver is not None:  # on-policy data: the driver acts, the label stays the expert's action
                action = np.asarray(self.driver(images[-1], task, state, action), np.float32)
            elif cfg.stochastic:  # executed action only; the stored label stays the expert's action
                action = np.clip(action + rng.normal(0.0, cfg.noise_std, action.shape), -1.0, 1.0)
            executed.append(action)
            if run.step(action):
                break
        n, step_info = len(states), run.info
        outcome = schema.OUTCOMES.index(outcome_name(step_info))
        frames = {
            **({schema.image_key(cfg.camera): np.stack(images)} if render else {}),
            **({schema.depth_key(cfg.camera): np.stack(depths)} if render and cfg.depth else {}),
            schema.STATE: np.stack(states),
            schema.ROBOT_STATE: np.stack(proprioception),
            schema.ACTION: np.stack(actions),
            schema.ROBOT_POSE: np.asarray(poses, np.float32),
            schema.GOAL_INDEX: np.full((n, 1), self.goals.index(goal), np.int64),
            schema.GOAL_POSITION: np.tile(np.asarray(info["goal_position"], np.float32), (n, 1)),
            schema.GOAL_VARIANT: np.full((n, 1), info["goal_variant"], np.int64),
            schema.EPISODE_SEED: np.full((n, 1), seed, np.int64),
            schema.EPISODE_OUTCOME: np.full((n, 1), outcome, np.int64),
            schema.EPISODE_PATH_LENGTH: np.full((n, 1), step_info["path_length"], np.float32),
            schema.EPISODE_SHORTEST_PATH: np.full((n, 1), step_info["shortest_path_length"], np.float32),
            **{schema.latent_key(d): np.asarray(latents[d], np.float32) for d in schema.LATENT_DIMS},
        }
        episode = Episode(
            attempt,
            seed,
            goal,
            task,
            outcome,
            float(step_info["path_length"]),
            float(step_info["shortest_path_length"]),
            frames,
        )
        return episode, np.stack(executed)

    def _replay(self, episode: Episode, executed: np.ndarray) -> None:
        """Play ``episode`` again with its executed actions, rendering each frame into ``episode.frames``;
        raises if the simulation does not pass through the same states."""
        cfg, env = self.cfg, self.env
        run = EpisodeRun(env, episode.seed, episode.goal, env.render)
        expected = episode.frames[schema.STATE]
        images = np.empty((len(executed), *env.config.image_size, 3), np.uint8)
        depths = np.empty_like(images) if cfg.depth else None  # encode_depth: gray in three channels
        for t, action in enumerate(executed):
            if not np.array_equal(np.asarray(run.state, np.float32), expected[t]):
                raise RuntimeError(
                    f"episode seed {episode.seed}: the rendered replay left the recorded states at "
                    f"step {t}; the simulation is not deterministic here"
                )
            images[t] = run.image
            if depths is not None:
                depths[t] = schema.encode_depth(env.render_depth())
            if run.step(action) != (t == len(executed) - 1):
                raise RuntimeError(
                    f"episode seed {episode.seed}: the rendered replay ended at step {t}, "
                    f"the recorded episode at step {len(executed) - 1}"
                )
        episode.frames[schema.image_key(cfg.camera)] = images
        if depths is not None:
            episode.frames[schema.depth_key(cfg.camera)] = depths

    def close(self) -> None:
        self.env.close()


def exit_with_parent(interval_s: float = 0.5) -> None:
    """In a spawned child: exit as soon as the parent process is gone (e.g. SIGKILLed), so no orphan keeps
    writing into files a resumed run owns."""
    import multiprocessing as mp

    parent = mp.parent_process()
    if parent is None:
        return

    def watch() -> None:
        while parent.is_alive():
            time.sleep(interval_s)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="exit-with-parent").start()


def _produce(cfg: Any, shard: int, first_attempt: int, queue, stop) -> None:
    exit_with_parent()
    try:
        roller = Roller(cfg, shard)
        attempt = first_attempt
        while not stop.is_set():
            episode = roller.episode(attempt)
            while not stop.is_set():
                try:
                    queue.put(("episode", episode), timeout=0.5)
                    break
                except Exception:  # queue.Full
                    continue
            attempt += 1
    except BaseException:
        queue.put(("error", traceback.format_exc()))


def episode_stream(
    cfg: Any, shard: int, first_attempt: int, pipeline: bool = True, driver: Driver | None = None
) -> Iterator[Episode]:
    """Episodes ``first_attempt, first_attempt + 1, ...`` of shard ``shard``; close it when done. A ``driver``
    runs in this process (it holds a policy the producer process could not be handed)."""
    if not pipeline or driver is not None:
        roller = Roller(cfg, shard, driver)
        try:
            attempt = first_attempt
            while True:
                yield roller.episode(attempt)
                attempt += 1
        finally:
            roller.close()
        return
    import multiprocessing as mp
    import queue as queue_module

    ctx = mp.get_context("spawn")
    episodes, stop = ctx.Queue(maxsize=QUEUE_EPISODES), ctx.Event()
    producer = ctx.Process(
        target=_produce, args=(cfg, shard, first_attempt, episodes, stop), name=f"lcla-rollout-{shard}", daemon=True
    )
    producer.start()
    try:
        while True:
            try:
                kind, payload = episodes.get(timeout=1.0)
            except queue_module.Empty:
                if not producer.is_alive():
                    raise RuntimeError(
                        f"rollout process of shard {shard} exited with code {producer.exitcode}"
                    ) from None
                continue
            if kind == "error":
                raise RuntimeError(f"rollout process of shard {shard} failed:\n{payload}")
            yield payload
    finally:
        stop.set()
        with contextlib.suppress(Exception):
            while True:
                episodes.get_nowait()
        producer.join(timeout=5)
        if producer.is_alive():
            producer.terminate()
            producer.join(timeout=5)
