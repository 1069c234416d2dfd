"""Expert benchmark: ``act`` latency at batch 1 and 256 on CPU, and PPO training throughput.

Paper: 5.00 ms per step on an RTX 4090 with Isaac Sim running (policy + simulation). Baselines in the
same run: a raw env step (no policy) for latency, and stepping the same 16 envs with random actions
(no policy, no learning) for PPO throughput. Medians of several repeats; the ratio targets fail the
benchmark (``reporting``), absolute numbers are informational.
"""

import statistics
import time

import numpy as np
import torch

from recorders.expert import FrozenExpert
from recorders.expert.hyperparameters import PPOConfig
from recorders.expert.train import TrainConfig, make_training_env
from recorders.sim import make_env

REPEATS = 7


def _median_seconds(fn, n: int) -> float:
    times = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        times.append((time.perf_counter() - t0) / n)
    return statistics.median(times)


def test_expert_act_latency_next_to_a_raw_env_step(bench):
    torch.set_num_threads(1)
    expert = FrozenExpert.random(seed=0)
    env = make_env("room_a")
    obs, _ = env.reset(seed=0)
    batch1, batch256 = obs[None], np.repeat(obs[None], 256, axis=0)
    expert.act(batch256)  # warm up
    t1 = _median_seconds(lambda: expert.act(batch1), 300)
    t256 = _median_seconds(lambda: expert.act(batch256), 30)
    zero = np.zeros(2, np.float32)

    def env_step():
        _, _, term, trunc, _ = env.step(zero)
        if term or trunc:
            env.reset()

    t_env = _median_seconds(env_step, 300)
    bench.row(
        "act latency, batch 1", t1 * 1e3, "ms", baseline=t_env * 1e3, baseline_name="one env step", max_ratio=2.0
    )  # the expert costs at most two env steps (measured: about 1x)
    bench.row(
        "act latency per state, batch 256",
        t256 / 256 * 1e3,
        "ms",
        baseline=t1 * 1e3,
        baseline_name="batch 1",
        max_ratio=0.25,
    )
    bench.row("control step (env + act batch 1)", (t_env + t1) * 1e3, "ms", target="<= 5.00 ms")
    bench.note("paper: 5.00 ms per control step (Isaac Sim + policy on an RTX 4090)")
    bench.finish()


def test_ppo_training_throughput_next_to_bare_env_stepping(tmp_path, bench):
    from stable_baselines3 import PPO

    from recorders.expert.sb3_io import policy_kwargs

    torch.set_num_threads(1)
    cfg = TrainConfig(output_dir=tmp_path, num_envs=16, ppo=PPOConfig(n_steps=128, batch_size=1024), progress_bar=False)
    hp = cfg.ppo
    venv = make_training_env(cfg)
    venv.reset()
    rng = np.random.default_rng(0)
    steps = 64
    t0 = time.perf_counter()
    for _ in range(steps):
        venv.step(rng.uniform(-1, 1, (cfg.num_envs, 2)).astype(np.float32))
    bare = steps * cfg.num_envs / (time.perf_counter() - t0)

    model = PPO(
        "MlpPolicy",
        venv,
        n_steps=hp.n_steps,
        batch_size=hp.batch_size,
        n_epochs=hp.n_epochs,
        gamma=hp.gamma,
        policy_kwargs=policy_kwargs(hp.critic_dims, hp.log_std_init, True),
        seed=0,
        device="cpu",
        verbose=0,
    )
    total = 3 * hp.n_steps * cfg.num_envs
    t0 = time.perf_counter()
    model.learn(total_timesteps=total)
    ppo = total / (time.perf_counter() - t0)
    venv.close()
    bench.row(
        "PPO training",
        ppo,
        "env steps/s",
        baseline=bare,
        baseline_name=f"bare stepping, {cfg.num_envs} envs",
        min_ratio=0.3,
        target=">= 3,000 env steps/s",
    )
    bench.note(f"n_steps {hp.n_steps}, batch {hp.batch_size}, n_epochs {hp.n_epochs}, {total} PPO steps")
    bench.finish()
