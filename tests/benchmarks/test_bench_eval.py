"""Evaluation benchmarks: episodes/s with N = 8 envs against the one-env loop on the same episodes, and per-step
inference ms per policy on CPU, split backbone / adapter / head, beside the paper's (RTX 4090).

Both sides run with one torch intra-op thread (``torch.set_num_threads(1)``, as ``lcla-eval`` sets it): the
one-env loop is one chain (render -> agent -> physics -> render) and cannot use a second core except inside
llvmpipe's rasteriser; the N = 8 run steps its envs in two groups of 4, one thread each (``workers=2``), so one
group's agent call runs on one core while the other group's rendering, physics or agent call runs on the other.
The N = 8 run with one lockstep loop (``workers=1``) is shown beside it, and the two workers with a renderer (GL
context) each instead of one shared under a lock (``renderers="per_worker"``). The bounds printed: from the agent's
per-row costs alone, and the same if each row cost only its matrix products (FLOPs counted by torch's
``FlopCounterMode``) at one thread's GEMM rate. Every measurement prints the 1-minute load
average before and after it and the CPU the run got (process CPU seconds per wall second: 2.0 is both cores):
the machine is shared, so compare ratios measured in the same run.

    MUJOCO_GL=egl PYOPENGL_PLATFORM=egl HF_HUB_OFFLINE=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 \\
        python -m pytest -q -s tests/benchmarks/test_bench_eval.py
"""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from models.policy_types import POLICY_TYPES

PAPER_MS = {"lclaa": 74.24, "pela": 69.06, "lcbc": 75.41, "expert": 5.00}
STEPS = 60  # control steps per episode (2 s): enough to time, short enough for a busy 2-core machine
REPEATS = 3  # interleaved repeats of the three runs; medians are quoted


def _policies(tmp_path: Path) -> dict[str, object]:
    """LCLAA, PELA, LCBC at the paper's adapter widths over a 128^2 backbone of lcla-tiny's published size
    (hidden 192, 6 layers, 64 patches; random weights: only the cost is measured)."""
    from lerobot.configs import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class

    import models.policies  # noqa: F401
    from models.backbones import load_backbone, save_tiny_backbone
    from models.eval.agents import PolicyAgent

    path = save_tiny_backbone(
        tmp_path / "tiny128", "siglip", image_size=128, patch_size=16, hidden_size=192, num_layers=6, num_heads=3
    )
    backbone = load_backbone(path)
    agents = {}
    for policy_type in POLICY_TYPES:
        config = PreTrainedConfig.get_choice_class(policy_type)(backbone=str(path), device="cpu")
        agents[policy_type] = PolicyAgent(get_policy_class(policy_type)(config, backbone=backbone))
    return agents


def _load() -> float:
    return os.getloadavg()[0]


def _agent_ms_per_row(agent, batches: tuple[int, ...], calls: int = 10) -> tuple[dict[int, float], dict[int, float]]:
    """``agent.act`` alone on fixed random frames: median ms per row at each batch size (one thread, no env), the
    batch sizes interleaved call by call so that they see the same load; as wall time and as the calling thread's
    CPU time (which other processes on the machine inflate far less)."""
    from recorders.agents import Observation

    rng = np.random.default_rng(0)
    observations = {
        b: Observation(
            images=rng.integers(0, 256, (b, 128, 128, 3), dtype=np.uint8),
            prompts=["go to the green sofa"] * b,
            states=np.zeros((b, 159), np.float32),
        )
        for b in batches
    }
    times: dict[int, list[float]] = {b: [] for b in batches}
    cpu: dict[int, list[float]] = {b: [] for b in batches}
    for i in range(calls + 1):
        for b, obs in observations.items():
            t0, c0 = time.perf_counter(), time.thread_time()
            agent.act(obs)
            if i:  # the first round warms up
                times[b].append(time.perf_counter() - t0)
                cpu[b].append(time.thread_time() - c0)
    return (
        {b: 1e3 * statistics.median(t) / b for b, t in times.items()},
        {b: 1e3 * statistics.median(t) / b for b, t in cpu.items()},
    )


def _gemm_floor_ms_per_row(agent, batch: int = 8) -> tuple[float, float]:
    """(matrix-product GFLOP per row of ``agent.act`` at ``batch``, counted by torch's FlopCounterMode: linear,
    convolution, attention; ms per row those FLOPs take at the GFLOP/s of one thread's 512^3 GEMM, measured now)."""
    from torch.utils.flop_counter import FlopCounterMode

    from recorders.agents import Observation

    rng = np.random.default_rng(1)
    obs = Observation(
        images=rng.integers(0, 256, (batch, 128, 128, 3), dtype=np.uint8),
        prompts=["go to the green sofa"] * batch,
        states=np.zeros((batch, 159), np.float32),
    )
    agent.act(obs)  # the prompt's text features memoised: its tower runs once per prompt, not per step
    counter = FlopCounterMode(display=False)
    with counter:
        agent.act(obs)
    gflop = counter.get_total_flops() / batch / 1e9
    a = torch.randn(512, 512)
    times = []
    for _ in range(30):
        t0 = time.perf_counter()
        a @ a
        times.append(time.perf_counter() - t0)
    gflops = 2 * 512**3 / min(times[5:]) / 1e9
    return gflop, 1e3 * gflop / gflops


def test_batched_evaluation_speed_and_inference_ms(bench, tmp_path):
    from lcla_data import schema
    from models.eval.agents import StateAgent
    from models.eval.evaluate import evaluate_agent
    from recorders.episodes import outcome
    from recorders.sim import EnvConfig

    torch.set_num_threads(1)  # both sides: see the module docstring
    env = EnvConfig(domain_randomization=False, image_size=(128, 128), episode_seconds=STEPS / schema.FPS)
    goals = ["green_sofa", "black_tv", "brown_shelf", "white_bed"]
    agents = _policies(tmp_path)
    lclaa = agents["lclaa"]
    load0 = _load()
    per_row, cpu_per_row = _agent_ms_per_row(lclaa, (1, 4, 8))
    bench.note(
        f"LCLAA agent.act alone, ms per row: batch 1 {per_row[1]:.1f}, batch 4 {per_row[4]:.1f}, batch 8 "
        f"{per_row[8]:.1f} (thread CPU ms {cpu_per_row[1]:.1f} / {cpu_per_row[4]:.1f} / {cpu_per_row[8]:.1f}; "
        f"load {load0:.1f} -> {_load():.1f})"
    )
    gflop, floor_ms = _gemm_floor_ms_per_row(lclaa)
    runs = {
        "one": (1, 1, "shared"),
        "loop8": (8, 1, "shared"),
        "two8": (8, 2, "shared"),
        "own8": (8, 2, "per_worker"),
    }  # (num_envs, workers, renderers)
    results: dict[str, list[dict]] = {k: [] for k in runs}
    call_ms: dict[str, dict[str, float]] = {}
    for _ in range(REPEATS):
        for key, (num_envs, workers, renderers) in runs.items():
            lclaa.timer.__init__()
            before, cpu = _load(), os.times()
            result = evaluate_agent(
                lclaa, env, 2, 10_000, num_envs=num_envs, goals=goals, workers=workers, renderers=renderers
            )  # 8 episodes
            after = os.times()
            result["load"] = (before, _load())
            # The CPU the process got: its user + system seconds per wall second (2.0 = both cores all the time).
            result["cores"] = (after.user + after.system - cpu.user - cpu.system) / result["seconds"]
            results[key].append(result)
            call_ms[key] = lclaa.timer.per_call_ms()
    one = results["one"][0]
    for key in ("loop8", "two8", "own8"):
        for result in results[key]:
            # The same episodes: job, steps, success, collision, timeout. Path lengths drift by the BLAS's batch-1 vs
            # batch-8 rounding only (bit-identical with lcla-eval --exact_batching, tests/models/eval/test_eval.py; not
            # used here because its 8-row calls slow the one-env baseline down 2.3x).
            assert [outcome(r) for r in one["records"]] == [outcome(r) for r in result["records"]]
    pairs = [
        (a["path_length"], b["path_length"])
        for key in ("loop8", "two8", "own8")
        for result in results[key]
        for a, b in zip(one["records"], result["records"], strict=True)
    ]
    drift = max(abs(a - b) / max(a, 1e-9) for a, b in pairs)
    drift_m = max(abs(a - b) for a, b in pairs)
    assert all(abs(a - b) <= 0.05 * a + 0.05 for a, b in pairs), pairs  # 5 % + 5 cm over a 2 s episode
    rate = {k: statistics.median(r["episodes_per_s"] for r in v) for k, v in results.items()}
    median = {k: min(v, key=lambda r, k=k: abs(r["episodes_per_s"] - rate[k])) for k, v in results.items()}
    print(
        f"\nLCLAA episodes/s (median of {REPEATS}): one env {rate['one']:.3f}, N=8 one loop {rate['loop8']:.3f}, "
        f"N=8 two workers {rate['two8']:.3f} (a renderer each: {rate['own8']:.3f}); ratio "
        f"{rate['two8'] / rate['one']:.2f}x"
    )
    bench.row(
        "LCLAA episodes/s, N=8 envs, 2 worker threads of 4",
        rate["two8"],
        "episodes/s",
        baseline=rate["one"],
        baseline_name="one-env loop, same 8 episodes, 1 torch thread both",
        min_ratio=4.0,
        target="issue 11",
    )
    bench.row(
        "LCLAA episodes/s, N=8 envs, 2 worker threads of 4, a renderer each",
        rate["own8"],
        "episodes/s",
        baseline=rate["one"],
        baseline_name="one-env loop",
    )
    bench.row(
        "LCLAA episodes/s, N=8 envs, one lockstep loop",
        rate["loop8"],
        "episodes/s",
        baseline=rate["one"],
        baseline_name="one-env loop",
    )
    env_steps = sum(r["episode_steps"] for r in one["records"])
    labels = {
        "one": "one-env loop",
        "loop8": "N=8 one loop",
        "two8": "N=8 2 workers (thread seconds)",
        "own8": "N=8 2 workers, a renderer each (thread seconds)",
    }
    for key, label in labels.items():
        med = median[key]
        t = med["timings"]
        bench.note(
            f"{label}: {med['seconds']:.2f} s (load {med['load'][0]:.1f} -> {med['load'][1]:.1f}, CPU "
            f"{med['cores']:.2f} cores; all runs "
            + ", ".join(f"{r['seconds']:.2f}" for r in results[key])
            + " s) = "
            + ", ".join(f"{k} {v:.2f}" for k, v in t.items())
            + f" s; per env step: agent {1e3 * t['act'] / env_steps:.1f} ms, render "
            f"{1e3 * t['render'] / env_steps:.1f} ms, physics {1e3 * t['step'] / env_steps:.2f} ms; agent "
            f"{call_ms[key]['total']:.1f} ms per call"
        )
    # What no scheduling can beat on 2 cores, from the per-row agent costs measured alone above (one moment, so
    # one load) and the one-env loop's env work per step (physics + render): a one-env step costs a1 + env; two
    # groups of 4 each on its own core cost (a4 + env) / 2 per row; no scheduling of N=8 rows beats every row
    # at batch 8 with all work spread perfectly over both cores, (a8 + env) / 2.
    env_ms = 1e3 * (median["one"]["timings"]["step"] + median["one"]["timings"]["render"]) / env_steps
    t_one = per_row[1] + env_ms
    bench.note(
        f"bounds on the ratio at N=8 on 2 cores: {t_one / ((per_row[4] + env_ms) / 2):.2f}x (2 groups of 4, "
        f"perfectly parallel, no GIL), {t_one / ((per_row[8] + env_ms) / 2):.2f}x (all rows at batch 8, all "
        f"work perfectly on 2 cores); env work {env_ms:.1f} ms per step; {os.cpu_count()} cores"
    )
    # The same bounds if every row cost only its matrix products at one thread's GEMM rate (no elementwise op, copy,
    # softmax or norm: unreachable) and the fixed cost per call stayed as measured: a_b = fixed / b + floor.
    fixed = (per_row[1] - per_row[8]) / (1 - 1 / 8)
    t_floor = fixed + floor_ms + env_ms
    bench.note(
        f"matrix products {gflop:.3f} GFLOP per row = {floor_ms:.1f} ms per row at one thread's GEMM rate; "
        f"fixed cost {fixed:.1f} ms per call: with only that per row, the bounds would be "
        f"{t_floor / ((fixed / 4 + floor_ms + env_ms) / 2):.2f}x (2 groups of 4) and "
        f"{t_floor / ((fixed / 8 + floor_ms + env_ms) / 2):.2f}x (any scheduling)"
    )
    bench.note(
        f"same outcomes for all 8 episodes in every run; largest path-length drift {100 * drift:.2f}% / "
        f"{100 * drift_m:.1f} cm (float rounding)"
    )
    for name, ms in (("lclaa", call_ms["one"]), *((k, None) for k in ("pela", "lcbc"))):
        if ms is None:
            agent = agents[name]
            evaluate_agent(agent, env, 1, 10_000, num_envs=1, goals=goals[:2])
            ms = agent.timer.per_call_ms()
        bench.row(
            f"{name.upper()} inference per step, batch 1 (bb {ms['backbone']:.1f} / ad {ms['adapter']:.1f} / "
            f"hd {ms['head']:.2f} ms)",
            ms["total"],
            "ms",
            target=f"paper {PAPER_MS[name]} ms on an RTX 4090",
        )
    ms8 = call_ms["loop8"]
    bench.row(
        f"LCLAA inference per step, batch 8 (bb {ms8['backbone']:.1f} / ad {ms8['adapter']:.1f} / hd "
        f"{ms8['head']:.2f} ms)",
        ms8["total"],
        "ms",
        target="per call of 8 rows",
    )
    expert = StateAgent.expert()
    evaluate_agent(expert, env, 1, 10_000, num_envs=1, goals=goals[:2])
    bench.row(
        "expert inference per step, batch 1",
        expert.timer.per_call_ms()["total"],
        "ms",
        target=f"paper {PAPER_MS['expert']} ms",
    )
    bench.finish()
