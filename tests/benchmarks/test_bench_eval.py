"""Evaluation benchmarks: episodes/s with N = 8 envs stepping together (one batched backbone call per step)
against the one-env loop on the same episodes, and per-step inference ms per policy on CPU, split backbone /
adapter / head, beside the paper's (RTX 4090)."""

from __future__ import annotations

import os
from pathlib import Path

import torch

PAPER_MS = {"lclaa": 74.24, "pela": 69.06, "lcbc": 75.41, "expert": 5.00}
STEPS = 60  # control steps per episode (2 s): enough to time, short enough for a busy 2-core machine


def _policies(tmp_path: Path) -> dict[str, object]:
    """LCLAA, PELA, LCBC at the paper's adapter widths over a 128^2 backbone of lcla-tiny's published size
    (hidden 192, 6 layers, 64 patches; random weights: only the cost is measured)."""
    from lerobot.configs import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class

    import models.policies  # noqa: F401
    from models.backbones import load_backbone, save_tiny_backbone
    from models.eval.agents import PolicyAgent

    path = save_tiny_backbone(tmp_path / "tiny128", "siglip", image_size=128, patch_size=16, hidden_size=192,
                              num_layers=6, num_heads=3)
    backbone = load_backbone(path)
    agents = {}
    for policy_type in ("lclaa", "pela", "lcbc"):
        config = PreTrainedConfig.get_choice_class(policy_type)(backbone=str(path), device="cpu")
        agents[policy_type] = PolicyAgent(get_policy_class(policy_type)(config, backbone=backbone))
    return agents


def test_batched_evaluation_speed_and_inference_ms(bench, tmp_path):
    from lcla_data import schema
    from models.eval.agents import StateAgent
    from models.eval.evaluate import evaluate_agent
    from recorders.episodes import outcome
    from recorders.sim import EnvConfig

    torch.set_num_threads(1)
    env = EnvConfig(domain_randomization=False, image_size=(128, 128), episode_seconds=STEPS / schema.FPS)
    goals = ["green_sofa", "black_tv", "brown_shelf", "white_bed"]
    agents = _policies(tmp_path)
    lclaa = agents["lclaa"]
    one = evaluate_agent(lclaa, env, 2, 10_000, num_envs=1, goals=goals)  # 8 episodes, one env
    one_ms = lclaa.timer.per_call_ms()
    lclaa.timer.__init__()
    batched = evaluate_agent(lclaa, env, 2, 10_000, num_envs=8, goals=goals)  # the same 8 episodes, 8 envs
    # The same episodes: job, steps, success, collision, timeout. Path lengths drift by MKL's batch-1 vs batch-8
    # rounding only (bit-identical with lcla-eval --exact_batching, tests/eval/test_eval.py; not used here
    # because its strict GEMMs slow the one-env baseline down).
    assert [outcome(r) for r in one["records"]] == [outcome(r) for r in batched["records"]]
    drift = max(abs(a["path_length"] - b["path_length"]) / max(a["path_length"], 1e-9)
                for a, b in zip(one["records"], batched["records"], strict=True))
    assert drift < 0.05
    print(f"\nLCLAA episodes/s: one env {one['episodes_per_s']:.3f}, N=8 {batched['episodes_per_s']:.3f}")
    bench.row("LCLAA episodes/s, N=8 envs batched", batched["episodes_per_s"], "episodes/s",
              baseline=one["episodes_per_s"], baseline_name="one-env loop, same 8 episodes", min_ratio=4.0,
              target=">= 4x the one-env loop")
    for label, result in (("one-env loop", one), ("N=8", batched)):
        t, env_steps = result["timings"], sum(r["episode_steps"] for r in result["records"])
        bench.note(f"{label}: {result['seconds']:.2f} s = " + ", ".join(f"{k} {v:.2f}" for k, v in t.items())
                   + f" s; per env step: agent {1e3 * t['act'] / env_steps:.1f} ms, render "
                   f"{1e3 * t['render'] / env_steps:.1f} ms, physics {1e3 * t['step'] / env_steps:.2f} ms")
    # What no scheduling of the N=8 work can beat: all of it spread perfectly over 2 cores, or everything but
    # the agent hidden behind a single-threaded batched agent call.
    work = sum(batched["timings"].values())
    bench.note(f"bounds on the ratio: {one['seconds'] / (work / 2):.2f}x (all N=8 work perfectly on 2 cores), "
               f"{one['seconds'] / batched['timings']['act']:.2f}x (env work hidden, agent on one core); "
               f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    bench.note(f"same outcomes for all 8 episodes; largest path-length drift {100 * drift:.2f}% (float rounding)")
    for name, ms in (("lclaa", one_ms), *((k, None) for k in ("pela", "lcbc"))):
        if ms is None:
            agent = agents[name]
            evaluate_agent(agent, env, 1, 10_000, num_envs=1, goals=goals[:2])
            ms = agent.timer.per_call_ms()
        bench.row(f"{name.upper()} inference per step, batch 1 (bb {ms['backbone']:.1f} / ad {ms['adapter']:.1f} / "
                  f"hd {ms['head']:.2f} ms)", ms["total"], "ms", target=f"paper {PAPER_MS[name]} ms on an RTX 4090")
    expert = StateAgent.expert()
    evaluate_agent(expert, env, 1, 10_000, num_envs=1, goals=goals[:2])
    bench.row("expert inference per step, batch 1", expert.timer.per_call_ms()["total"], "ms",
              target=f"paper {PAPER_MS['expert']} ms")
    bench.finish()
