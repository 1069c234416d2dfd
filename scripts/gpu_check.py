"""GPU check before a paper-scale run (``scripts/gpu_check.sh``; docs/reproducing.md "1. Check the GPU").

A few minutes on one GPU, no download: a random-weight model of SigLIP2 base's shapes (``save_siglip2_base_sized``:
768 wide, 12 layers, 196 patches of a 224^2 image, 64 text positions, Gemma's tokenizer made offline) saved as a
snapshot, then:

1. CUDA and bf16 available;
2. LCLAA at the paper's widths over it, batch 1 and 64: backbone, adapter and head ms per step (fp32 as ``lcla-eval``
   runs it, and under bf16 autocast), beside the paper's 74.24 ms per step (RTX 4090, Isaac Sim running);
3. training samples/s (64 frames x 5 views per step, as ``lcla-train``): features from the embedding cache (fp16 rows
   copied to the device) and computed by the backbone every step (``--cache_views=on_the_fly``), and which of the
   two to train with (``on_the_fly`` where it is no slower: ``cache_views_choice``); peak GPU memory;
4. one short ``lcla-record`` / ``lcla-augment`` / ``lcla-train`` / ``lcla-eval`` over that snapshot on the device.

Writes ``gpu_check.json`` and ``gpu_check.md`` (``measure | value | baseline | ratio | target | verdict``) under
``--output_dir``; exits 1 if a check with a target fails. ``--device=cpu --size=tiny`` runs the same on a CPU in a
minute or two (``tests/scripts/test_gpu_check.py``). The weights are random: times mean something, actions do not.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # run as a file: the repository's packages first

from lcla_data import schema  # noqa: E402
from lcla_data.cli import run_cli  # noqa: E402
from recorders.expert.spec import PAPER_MAIN_TABLE  # noqa: E402

logger = logging.getLogger(__name__)  # __main__ when run as a file: lcla_data.cli configures it

PAPER_STEP_MS = PAPER_MAIN_TABLE["lclaa"]["inference_ms"]  # 74.24 ms per step, RTX 4090 (paper, main table)
TINY_LCLAA = {"hidden_dim": 32, "num_heads": 2, "num_queries": 2, "num_blocks": 1, "score_hidden_dim": 32}
Size = Literal["base", "tiny"]


@dataclass
class GpuCheckConfig:
    device: str = "cuda"  # torch device to check (cpu: run this script without a GPU)
    size: Size = "base"  # base: SigLIP2 base's shapes and the paper's LCLAA widths; tiny: a 32-wide toy of both
    layers: int | None = None  # layers per tower (None: 12 for base, 2 for tiny)
    output_dir: Path = Path("outputs/gpu_check")  # gpu_check.json, gpu_check.md, the snapshot and the short run
    batch_sizes: list[int] = field(default_factory=lambda: [1, 64])  # inference batch sizes timed
    repeats: int = 10  # timed calls per measure, after 2 warm-up calls
    train_frames: int = 64  # frames per training step (x 5 views, as lcla-train folds them)
    train_steps: int = 5  # timed training steps per mode, after 1 warm-up step
    commands: bool = True  # also run lcla-record, lcla-augment, lcla-train and lcla-eval (short)
    record_frames: int = 200  # frames recorded for the short run


# ---------------------------------------------------------------------------------------------- measuring
def synchronize(device: Any) -> None:
    import torch

    if torch.device(device).type == "cuda":
        torch.cuda.synchronize(device)


def timed(fn: Any, device: Any, repeats: int, warmup: int = 2) -> tuple[float, Any]:
    """(mean seconds per call of ``fn()`` over ``repeats`` calls after ``warmup``, the last result)."""
    for _ in range(warmup):
        out = fn()
    synchronize(device)
    t0 = time.perf_counter()
    for _ in range(repeats):
        out = fn()
    synchronize(device)
    return (time.perf_counter() - t0) / repeats, out


def autocast(device: Any, precision: str) -> Any:
    import contextlib

    import torch

    if precision == "bf16":
        return torch.autocast(torch.device(device).type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


def step_latency(policy: Any, batch: int, device: Any, precision: str, repeats: int) -> dict[str, float]:
    """ms per step of each of PolicyAgent's stages (backbone, adapter, head) at ``batch`` uint8 224^2 images."""
    import numpy as np
    import torch

    from models.eval.inference import encode_images  # lazy: torch

    size = policy.backbone.image_processor.size
    height, width = (size["height"], size["width"]) if "height" in size else (size["shortest_edge"],) * 2
    images = torch.from_numpy(np.random.default_rng(0).integers(0, 256, (batch, height, width, 3), dtype=np.uint8))
    prompts = [f"go to the object number {i % 8}" for i in range(batch)]
    with torch.no_grad(), autocast(device, precision):

        def backbone() -> Any:
            patches, pooled = encode_images(policy.backbone, images, pooled=policy.reads_pooled_image)
            text, text_pooled = policy.encode_text(prompts)
            return {"patches": patches, "image_pooled": pooled, "text": text, "text_pooled": text_pooled}

        seconds_backbone, features = timed(backbone, device, repeats)
        seconds_adapter, outputs = timed(lambda: policy.predict(features), device, repeats)
        seconds_head, _ = timed(lambda: policy.action_from_outputs(outputs), device, repeats)
    ms = {"backbone": 1e3 * seconds_backbone, "adapter": 1e3 * seconds_adapter, "head": 1e3 * seconds_head}
    return {**ms, "total": sum(ms.values())}


def training_rate(policy: Any, frames: int, device: Any, precision: str, steps: int, cached: bool) -> float:
    """Training samples/s of ``policy.forward`` + backward + AdamW on ``frames`` frames x 5 views: features from
    fp16 host rows (the cache) or the backbone on float CHW images (on the fly)."""
    import numpy as np
    import torch

    from models.policies.common.views import TEXT_KEY, TEXT_POOLED_KEY, patches_key, pooled_key  # lazy: lerobot

    views, dims, config = list(policy.config.train_views), policy.backbone.dims, policy.config
    rng = np.random.default_rng(0)
    prompts = [f"go to the object number {i % 8}" for i in range(frames)]
    base = {
        config.latent_key: torch.randn(frames, config.latent_dim, device=device),
        schema.ACTION: torch.rand(frames, 2, device=device) * 2 - 1,
        "task": prompts,
    }
    if cached:
        rows = {
            v: (
                rng.standard_normal((frames, dims.num_patches, dims.image_dim)).astype(np.float16),
                rng.standard_normal((frames, dims.embed_dim)).astype(np.float16),
            )
            for v in views
        }
        with torch.no_grad():
            text, text_pooled = policy.encode_text(prompts)
    else:
        size = policy.backbone.image_processor.size
        side = size.get("height", size.get("shortest_edge"))
        images = {v: torch.rand(frames, 3, side, side, device=device) for v in views}
    optimizer = torch.optim.AdamW(policy.get_optim_params(), lr=1e-4)
    policy.train()

    def step() -> None:
        batch = dict(base)
        if cached:  # as EmbeddingCache.image_features: fp16 rows to the device, in the backbone's dtype
            for v, (patches, pooled) in rows.items():
                batch[patches_key(v)] = torch.from_numpy(patches).to(device, policy.backbone.dtype)
                batch[pooled_key(v)] = torch.from_numpy(pooled).to(device, policy.backbone.dtype)
            batch[TEXT_KEY], batch[TEXT_POOLED_KEY] = text, text_pooled
        else:
            batch.update(images)
        with autocast(device, precision):
            loss, _ = policy.forward(batch)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    seconds, _ = timed(step, device, steps, warmup=1)
    policy.eval()
    return frames * len(views) / seconds


def cache_views_choice(cached_rate: float, on_the_fly_rate: float) -> str:
    """``on_the_fly`` where the backbone every step trains at least as fast as features read from the cache (a fast
    GPU: no cache to build, no disk), else ``auto`` (the cache of what fits; docs/reproducing.md "The embedding
    cache"). The cache's rate here is from rows in memory: a cache read from disk is no faster."""
    return "on_the_fly" if on_the_fly_rate >= cached_rate else "auto"


# ---------------------------------------------------------------------------------------------- commands
def run_command(name: str, args: list[str], log: Path) -> dict[str, Any]:
    """``python -m <module> args`` (an lcla-* command), its output in ``log``: exit code and seconds."""
    modules = {
        "lcla-record": "recorders.record",
        "lcla-augment": "lcla_data.augment",
        "lcla-train": "models.train",
        "lcla-eval": "models.eval.evaluate",
    }
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    t0 = time.perf_counter()
    with log.open("w") as out:
        code = subprocess.run(
            [sys.executable, "-m", modules[name], *args], stdout=out, stderr=subprocess.STDOUT, env=env, cwd=REPO
        ).returncode
    seconds = time.perf_counter() - t0
    logger.info("%s: exit %d in %.1f s (log %s)", name, code, seconds, log)
    return {"command": f"{name} {' '.join(args)}", "exit_code": code, "seconds": seconds, "log": str(log)}


def short_run(cfg: GpuCheckConfig, snapshot: Path, widths: dict[str, Any]) -> list[dict[str, Any]]:
    """Record, augment, train LCLAA a few steps and evaluate one episode per room on ``cfg.device``."""
    out = cfg.output_dir / "run"
    if out.exists():  # this script's own scratch run: the lcla-* commands refuse to overwrite a previous one
        shutil.rmtree(out)
    data = out / "rec"
    small = cfg.size == "tiny"
    record = [
        f"--root={data}",
        f"--num_frames={cfg.record_frames}",
        "--keep=all",
        "--progress=false",
        f"--env.episode_seconds={0.7 if small else 3}",  # 21 or 90 steps at 30 Hz: several episodes
        "--env.start_max_path_fraction=null",
    ]  # starts >= 2 m away in 3 s: none finishable, so no cap
    record += ["--env.image_size=[64,64]"] if small else []
    train = [
        "--policy.type=lclaa",
        f"--policy.backbone={snapshot}",
        f"--dataset.root={data}_aug",
        f"--output_dir={out / 'train'}",
        "--steps=3",
        f"--batch_size={min(cfg.train_frames, 16)}",
        "--num_workers=2",
        "--progress=false",
        f"--cache_dir={out / 'cache'}",
        *[f"--policy.{k}={v}" for k, v in widths.items()],
    ]
    evaluate = [
        f"--policy.path={out / 'train'}",
        f"--policy.device={cfg.device}",
        "--episodes_per_goal=1",
        "--max_goals=1",
        "--progress=false",
        f"--output_dir={out / 'eval'}",
        f"--env.episode_seconds={0.5 if small else 3}",
    ]
    evaluate += ["--env.image_size=[64,64]"] if small else []
    steps = [
        ("lcla-record", record),
        ("lcla-augment", [f"--src={data}", "--progress=false"]),
        ("lcla-train", train),
        ("lcla-eval", evaluate),
    ]
    done = []
    for name, args in steps:
        done.append(run_command(name, args, out.parent / f"{name}.log"))
        if done[-1]["exit_code"] != 0:
            break
    return done


# ---------------------------------------------------------------------------------------------- report
def measure(
    name: str, value: Any, unit: str = "", baseline: float | None = None, target: Any = None, verdict: str | None = None
) -> dict[str, Any]:
    ratio = value / baseline if isinstance(value, float) and baseline else None
    return {
        "measure": name,
        "value": value,
        "unit": unit,
        "baseline": baseline,
        "ratio": ratio,
        "target": target,
        "verdict": verdict or ("info" if target is None else "pass" if value == target else "FAIL"),
    }


def markdown(report: dict[str, Any]) -> str:
    def cell(x: Any) -> str:
        return "--" if x is None else f"{x:.2f}" if isinstance(x, float) else str(x)

    lines = [
        f"# GPU check: {report['device_name']} ({report['size']}, {report['layers']} layers per tower)",
        "",
        "| measure | value | baseline | ratio | target | verdict |",
        "|---|---|---|---|---|---|",
    ]
    for m in report["measures"]:
        lines.append(
            f"| {m['measure']} | {f'{cell(m["value"])} {m["unit"]}'.strip()} | {cell(m['baseline'])} | "
            f"{cell(m['ratio'])} | {cell(m['target'])} | {m['verdict']} |"
        )
    lines += [
        "",
        "Baseline: the paper's LCLA step, 74.24 ms on an RTX 4090 with Isaac Sim running (main table), "
        "beside ours per batched step of the random-weight SigLIP2-base-sized model (times only: the weights "
        "are random). Training samples/s: one sample is one view of one frame (5 per frame).",
    ]
    for c in report["commands"]:
        lines.append(f"- `{c['command']}`: exit {c['exit_code']}, {c['seconds']:.1f} s")
    return "\n".join(lines) + "\n"


def gpu_check(cfg: GpuCheckConfig) -> dict[str, Any]:
    import torch
    from lerobot.configs import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class

    import models.policies  # noqa: F401  # lazy: lerobot (registers the policy types)
    from models.backbones import load_backbone, save_tiny_backbone  # lazy: torch
    from models.backbones.tiny import save_siglip2_base_sized  # lazy: torch

    cfg.output_dir.mkdir(parents=True, exist_ok=True)
    device = torch.device(cfg.device)
    cuda = torch.cuda.is_available()
    wants_cuda = device.type == "cuda"
    if wants_cuda and not cuda:
        raise ValueError(
            "device: cuda asked for but torch.cuda.is_available() is False (no GPU or no CUDA torch "
            "build); pass --device=cpu to check this script without a GPU"
        )
    bf16 = cuda and torch.cuda.is_bf16_supported()
    measures = [
        measure("CUDA available", cuda, target=True if wants_cuda else None),
        measure("bf16 supported", bf16, target=True if wants_cuda else None),
    ]
    layers = cfg.layers or (12 if cfg.size == "base" else 2)
    snapshot = cfg.output_dir / ("siglip2-base-sized" if cfg.size == "base" else "siglip2-tiny")
    if not (snapshot / "config.json").is_file():
        if cfg.size == "base":
            save_siglip2_base_sized(snapshot, num_layers=layers)
        else:
            save_tiny_backbone(snapshot, "siglip", tokenizer="gemma", num_layers=layers, max_length=64)
    widths = {} if cfg.size == "base" else TINY_LCLAA  # base: the paper's widths (LCLAAConfig's defaults)
    backbone = load_backbone(snapshot, device=device)
    config = PreTrainedConfig.get_choice_class("lclaa")(backbone=str(snapshot), device=device.type, **widths)
    policy = get_policy_class("lclaa")(config, backbone=backbone).to(device).eval()
    logger.info("%s over %s: %d adapter parameters", policy.name, backbone.label, policy.num_adapter_parameters())

    for precision in ["fp32", "bf16"] if bf16 or device.type == "cpu" else ["fp32"]:  # bf16: CPU autocast too
        for batch in cfg.batch_sizes:
            ms = step_latency(policy, batch, device, precision, cfg.repeats)
            logger.info("batch %d %s: %s ms", batch, precision, {k: round(v, 2) for k, v in ms.items()})
            for stage in ("backbone", "adapter", "head"):
                measures.append(measure(f"{stage} ms per step, batch {batch}, {precision}", ms[stage], "ms"))
            measures.append(
                measure(
                    f"LCLAA step ms, batch {batch}, {precision} (paper: RTX 4090)",
                    ms["total"],
                    "ms",
                    baseline=PAPER_STEP_MS,
                )
            )
    precision = "bf16" if bf16 else "fp32"
    rates = {}
    for cached in (True, False):
        rates[cached] = training_rate(policy, cfg.train_frames, device, precision, cfg.train_steps, cached)
        how = "from the embedding cache" if cached else "on the fly (backbone every step)"
        logger.info("training %s: %.1f samples/s", how, rates[cached])
        measures.append(measure(f"training samples/s, {how}, {precision}", rates[cached], "samples/s"))
    measures.append(
        measure("lcla-train --cache_views to pass on this machine", cache_views_choice(rates[True], rates[False]))
    )
    if wants_cuda:  # the most the backbone, adapter, activations and optimizer state held at once
        measures.append(
            measure(
                "peak GPU memory allocated (every measure above)", torch.cuda.max_memory_allocated(device) / 1e9, "GB"
            )
        )
    del policy, backbone
    commands = short_run(cfg, snapshot, widths) if cfg.commands else []
    for c in commands:
        measures.append(measure(f"{c['command'].split()[0]} exit code", c["exit_code"], target=0))
    report = {
        "device": str(device),
        "device_name": torch.cuda.get_device_name(device) if wants_cuda else "CPU",
        "size": cfg.size,
        "layers": layers,
        "snapshot": str(snapshot),
        "torch": torch.__version__,
        "measures": measures,
        "commands": commands,
    }
    (cfg.output_dir / "gpu_check.json").write_text(json.dumps(report, indent=2, default=str) + "\n")
    (cfg.output_dir / "gpu_check.md").write_text(markdown(report))
    logger.info(
        "wrote %s and %s\n%s", cfg.output_dir / "gpu_check.json", cfg.output_dir / "gpu_check.md", markdown(report)
    )
    failed = [m["measure"] for m in measures if m["verdict"] == "FAIL"]
    if failed:
        raise SystemExit(f"lcla-gpu-check: error: failed: {', '.join(failed)} (see {cfg.output_dir / 'gpu_check.md'})")
    return report


def main(argv: list[str] | None = None) -> None:
    run_cli("gpu-check", GpuCheckConfig, gpu_check, argv)


if __name__ == "__main__":
    main()
