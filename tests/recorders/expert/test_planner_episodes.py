"""The planner's labelled episodes (``recorders.expert.planner.labelled_episodes``, the BC warm start's and DAgger's
data) are the episodes of the env's own loop: the same visited states, labels, discounted returns, success rate
and student share as resetting and stepping the env by hand with the same draws."""

from __future__ import annotations

import numpy as np


def hand_loop(env, planner, jobs, rng, gamma, student, beta, label_clip):
    """The env's gymnasium loop, written out: what ``labelled_episodes`` computes, step by step."""
    obs_list, labels, returns, successes, student_steps = [], [], [], 0, 0
    for goal, seed, noise in jobs:
        obs, _ = env.reset(seed=seed, options={"goal": goal})
        rewards = []
        while True:
            label = planner.action()
            obs_list.append(obs)
            labels.append(np.clip(label, -label_clip, label_clip))
            if rng.random() >= beta:
                action = np.asarray(student(obs), np.float32)
                student_steps += 1
            else:
                action = np.clip(label + rng.normal(0, noise, 2), -1, 1)
            obs, reward, terminated, truncated, info = env.step(action)
            rewards.append(reward)
            if terminated or truncated:
                break
        successes += int(info["is_success"])
        episode_returns, ret = [], 0.0
        for reward in reversed(rewards):
            ret = reward + gamma * ret
            episode_returns.append(ret)
        returns += reversed(episode_returns)
    return {
        "obs": np.asarray(obs_list, np.float32),
        "actions": np.asarray(labels, np.float32),
        "returns": np.asarray(returns, np.float32),
        "success_rate": np.float32(successes / len(jobs)),
        "episodes": len(jobs),
        "student_fraction": np.float32(student_steps / len(obs_list)),
    }


def test_labelled_episodes_are_the_envs_own_loop_with_the_same_draws():
    from recorders.expert.planner import GeodesicPlanner, labelled_episodes
    from recorders.sim import make_env
    from recorders.sim.config import EnvConfig
    from recorders.sim.reward import TrainingReward

    # The training objective's wrapper (its reward is what the returns discount); 6 s episodes keep this short, and
    # the student's share makes some of them fail.
    env = TrainingReward(make_env(EnvConfig(room="room_a", episode_seconds=6.0)), 0.05, 50.0)
    planner = GeodesicPlanner(env)
    jobs = [("black_tv", 3, 0.3), ("brown_shelf", 4, 0.0), ("green_sofa", 5, 0.5)]

    def student(obs):
        return np.tanh(obs[:2] * 0.5)

    got = labelled_episodes(env, planner, jobs, np.random.default_rng(1), 0.97, student, 0.6, 0.5)
    want = hand_loop(env, planner, jobs, np.random.default_rng(1), 0.97, student, 0.6, 0.5)
    assert sorted(got) == sorted(want)
    for key, value in want.items():
        np.testing.assert_array_equal(got[key], value, err_msg=key)
    assert 0 < got["student_fraction"] < 1 and len(got["obs"]) == len(got["returns"]) > 0
    env.close()
