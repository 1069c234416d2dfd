"""The lockstep runner's own parts (``recorders.runner``, ``recorders.ego_renderer``, ``recorders.episodes``): env
copies, the one shared ego renderer, the phase timings, and that a batched run reproduces the one-env loop's
episodes."""

from __future__ import annotations

import numpy as np
import pytest
from eval_helpers import short_env


def test_env_copies_play_like_freshly_built_envs():
    from recorders.runner import make_envs
    from recorders.sim import make_env

    config = short_env(20, domain_randomization=True)
    first, copy = make_envs(config, 2)
    fresh = make_env(config)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (20, 2))
    for goal, seed in (("black_tv", 3), ("green_sofa", 11)):  # a copy keeps nothing of a previous episode
        runs = []
        for env in (first, copy, fresh):
            obs, info = env.reset(seed=seed, options={"goal": goal})
            trace = [obs, info["shortest_path_length"], env.model.geom_rgba.copy()]
            for a in actions:
                obs, reward, terminated, truncated, info = env.step(a)
                trace += [obs, reward]
                if terminated or truncated:
                    trace.append(info["path_length"])
                    break
            runs.append(trace)
        for other in runs[1:]:
            assert len(other) == len(runs[0])
            for x, y in zip(runs[0], other, strict=True):
                np.testing.assert_array_equal(x, y)
    for env in (first, copy, fresh):
        env.close()


def test_one_shared_renderer_draws_each_env_as_its_own_render():
    """One ``EgoRenderer`` over envs in different light levels, camera heights and random colours gives every
    env exactly the pixels of that env's ``render()``."""
    from recorders.ego_renderer import EgoRenderer
    from recorders.runner import make_envs

    envs = make_envs(short_env(20, domain_randomization=True), 3)
    options = [
        {"goal": "black_tv"},
        {"goal": "green_sofa", "light_level": "low"},
        {"goal": "green_sofa", "camera_height_offset": 0.2},
    ]
    for k, (env, opts) in enumerate(zip(envs, options, strict=True)):
        env.reset(seed=k, options=opts)
    renderer = EgoRenderer(envs[0])
    out = np.zeros((len(envs), *renderer.shape), np.uint8)
    try:
        for step in range(3):
            for k, env in enumerate(envs):
                if step:
                    env.step(np.array([0.8, 0.3]))
                renderer.render(env, out[k])
                np.testing.assert_array_equal(out[k], env.render())
            assert all(not np.array_equal(out[0], out[k]) for k in (1, 2))
    finally:
        renderer.close()
        for env in envs:
            env.close()


def test_timings_cover_the_run():
    from recorders.agents import StateAgent
    from recorders.episodes import EpisodeJob
    from recorders.runner import PHASES, run_episodes

    agent = StateAgent(lambda states: np.tile([0.6, 0.5], (len(states), 1)), "straight")
    jobs = [EpisodeJob("black_tv", seed, "") for seed in range(3)]
    timings: dict[str, float] = {}
    records = run_episodes(agent, jobs, short_env(10), num_envs=2, timings=timings)
    assert len(records) == 3 and set(timings) == set(PHASES)
    assert all(v >= 0 for v in timings.values()) and timings["step"] > 0 and timings["render"] == 0


def test_two_worker_threads_play_the_one_loops_episodes():
    """``workers=2``: two threads, each stepping its own group of envs with its own renderer, give every job the
    record the one lockstep loop gives it (a state agent: no batch rounding), in job order; an agent that is not
    thread safe runs in one loop whatever ``workers`` says."""
    from recorders.agents import StateAgent
    from recorders.episodes import EpisodeJob
    from recorders.runner import run_episodes

    def policy(states):
        return np.stack([np.tanh(states[:, 0] + 0.5), np.tanh(0.6 - states[:, 1])], axis=1)

    jobs = [
        EpisodeJob(goal, seed, "", i)
        for i, (goal, seed) in enumerate(
            [("black_tv", 1), ("green_sofa", 2), ("black_tv", 3), ("green_sofa", 4), ("black_tv", 5)]
        )
    ]
    one = run_episodes(StateAgent(policy, "p"), jobs, short_env(12), num_envs=1)
    agent = StateAgent(policy, "p")
    agent.thread_safe = True
    timings: dict[str, float] = {}
    two = run_episodes(agent, jobs, short_env(12), num_envs=4, workers=2, timings=timings)
    assert two == one and [r["seed"] for r in two] == [1, 2, 3, 4, 5]
    assert timings["step"] > 0 and agent.timer.calls > 0
    with pytest.raises(ValueError, match="renderers: expected one of \\['shared', 'per_worker'\\], found 'each'"):
        run_episodes(agent, jobs, short_env(12), renderers="each")
    with pytest.raises(ValueError, match="workers: expected >= 1, found 0"):
        run_episodes(agent, jobs, short_env(12), workers=0)


def test_an_episode_run_ends_as_the_envs_own_loop_and_names_its_outcome():
    """``EpisodeRun``, the one episode loop (the runner's and the recorder's): the same states and final ``info`` as
    stepping the env by hand, a frame after every step but the last, and success before collision before timeout."""
    from recorders.episodes import EpisodeRun, outcome_name
    from recorders.sim import make_env

    env, actions = make_env(short_env(12)), np.tile([0.8, 0.6], (12, 1))
    state, _ = env.reset(seed=4, options={"goal": "black_tv"})
    by_hand = [state]
    for action in actions:
        state, _, terminated, truncated, final = env.step(action)
        by_hand.append(state)
        if terminated or truncated:
            break
    frames = []

    def render():
        frames.append(env.render())
        return frames[-1]

    run = EpisodeRun(env, 4, "black_tv", render)
    played = [run.state]
    for action in actions:
        ended = run.step(action)
        played.append(run.state)
        if ended:
            break
    np.testing.assert_array_equal(np.stack(played), np.stack(by_hand))
    assert run.done and run.info["path_length"] == final["path_length"] and len(frames) == len(played) - 1
    assert outcome_name(run.info) == "timeout" == outcome_name({"is_success": 0.0, "collision": 0.0})
    assert outcome_name({"is_success": True, "collision": True}) == "success"
    assert outcome_name({"is_success": False, "collision": True}) == "collision"
    env.close()
