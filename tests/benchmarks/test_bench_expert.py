"""Expert benchmark: ``act`` latency at batch 1 and 256 on CPU, and PPO training throughput.

Paper: 5.00 ms per step on an RTX 4090 with Isaac Sim running (policy + simulation). Baselines in the
same run: a raw env step (no policy) for latency, and stepping the same 16 envs with random actions
(no policy, no learning) for PPO throughput. Medians of several repeats; asserts only that the numbers
were measured (the machines are noisy and shared).
"""

import statistics
import time

import numpy as np
import torch

from recorders.expert import FrozenExpert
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


def test_expert_act_latency_next_to_a_raw_env_step():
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
    print(f"\n[bench expert] act batch 1:   {t1 * 1e3:.3f} ms  ({t1 / t_env:.2f} x one env step "
          f"{t_env * 1e3:.3f} ms; paper 5.00 ms per step incl. Isaac Sim on an RTX 4090)")
    print(f"[bench expert] act batch 256: {t256 * 1e3:.3f} ms  ({t256 / 256 * 1e6:.1f} us per state, "
          f"{t256 / t1:.1f} x batch 1)")
    print(f"[bench expert] control step (env + act batch 1): {(t_env + t1) * 1e3:.3f} ms "
          f"({(t_env + t1) / 5e-3:.3f} x the paper's 5.00 ms)")
    assert t1 > 0 and t256 > 0 and t_env > 0


def test_ppo_training_throughput_next_to_bare_env_stepping(tmp_path):
    from stable_baselines3 import PPO

    from recorders.expert.sb3_io import policy_kwargs

    torch.set_num_threads(1)
    cfg = TrainConfig(output_dir=tmp_path, num_envs=16, n_steps=128, batch_size=1024, progress_bar=False)
    venv = make_training_env(cfg)
    venv.reset()
    rng = np.random.default_rng(0)
    steps = 64
    t0 = time.perf_counter()
    for _ in range(steps):
        venv.step(rng.uniform(-1, 1, (cfg.num_envs, 2)).astype(np.float32))
    bare = steps * cfg.num_envs / (time.perf_counter() - t0)

    model = PPO("MlpPolicy", venv, n_steps=cfg.n_steps, batch_size=cfg.batch_size, n_epochs=cfg.n_epochs,
                gamma=cfg.gamma, policy_kwargs=policy_kwargs(cfg.critic_dims, cfg.log_std_init, True),
                seed=0, device="cpu", verbose=0)
    total = 3 * cfg.n_steps * cfg.num_envs
    t0 = time.perf_counter()
    model.learn(total_timesteps=total)
    ppo = total / (time.perf_counter() - t0)
    venv.close()
    print(f"\n[bench expert] PPO training: {ppo:,.0f} env steps/s with {cfg.num_envs} envs, "
          f"n_epochs {cfg.n_epochs} ({ppo / bare:.2f} x bare stepping of the same envs: {bare:,.0f} steps/s)")
    assert ppo > 0 and bare > 0
