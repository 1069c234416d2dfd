"""Policy benchmarks: LCLAA's adapter at SigLIP2-base dims (paper: 196 patches x 768, text 768), the
policy end to end on a 128^2 backbone, training samples/s with and without the embedding cache, peak
memory, and the parameter counts beside the paper's (Table 1, backbone excluded)."""

from __future__ import annotations

import resource
import statistics
import time

import torch

SIGLIP2_BASE = {"image_dim": 768, "num_patches": 196, "text_dim": 768, "embed_dim": 768}
PAPER_PARAMS_M = {"lclaa": 13.0, "pela": 1.2, "lcbc": 13.7}


def median_ms(fn, repeats: int = 7, inner: int = 20) -> float:
    with torch.no_grad():
        for _ in range(3):
            fn()
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            for _ in range(inner):
                fn()
            times.append((time.perf_counter() - start) / inner * 1e3)
    return statistics.median(times)


def test_policy_latency_and_parameter_counts(bench, tmp_path):
    from models.backbones import load_backbone, save_tiny_backbone
    from models.policies.common.modeling_common import mlp
    from models.policies.lcbc.configuration_lcbc import LCBCConfig
    from models.policies.lclaa.adapter import LCLAAAdapter
    from models.policies.lclaa.configuration_lclaa import LCLAAConfig
    from models.policies.lclaa.modeling_lclaa import LCLAAPolicy
    from models.policies.pela.configuration_pela import PELAConfig

    torch.set_num_threads(1)  # a shared 2-core machine: one thread keeps repeats comparable
    d = SIGLIP2_BASE
    cfg = LCLAAConfig(device="cpu")
    adapter = LCLAAAdapter.from_config(cfg, d["image_dim"], d["text_dim"], cfg.latent_dim).eval()
    patches, text = torch.randn(1, d["num_patches"], d["image_dim"]), torch.randn(1, d["text_dim"])
    # Baseline: one standard transformer encoder layer at the adapter's width over the same 196 tokens.
    layer = torch.nn.TransformerEncoderLayer(cfg.hidden_dim, cfg.num_heads, 4 * cfg.hidden_dim, batch_first=True).eval()
    tokens = torch.randn(1, d["num_patches"], cfg.hidden_dim)
    adapter_ms, layer_ms = median_ms(lambda: adapter(patches, text)), median_ms(lambda: layer(tokens))
    bench.row(
        "LCLAA forward, batch 1, SigLIP2-base dims",
        adapter_ms,
        "ms",
        baseline=layer_ms,
        baseline_name="1 transformer layer, 196 x 512",
        max_ratio=3.0,
        target="<= 3 ms",
    )

    # End to end on a 128^2 backbone of lcla-tiny's published size (hidden 192, 6 layers, 64 patches);
    # random weights (the pretrained lcla-tiny is not in this tree yet): only the cost is measured.
    path = save_tiny_backbone(
        tmp_path / "tiny128", "siglip", image_size=128, patch_size=16, hidden_size=192, num_layers=6, num_heads=3
    )
    backbone = load_backbone(path)
    policy = LCLAAPolicy(LCLAAConfig(backbone=str(path), device="cpu"), backbone=backbone).eval()
    image = torch.randint(0, 256, (1, 128, 128, 3), dtype=torch.uint8)
    obs = {"observation.images.ego": image, "task": ["go to the red armchair"]}
    e2e_ms = median_ms(lambda: policy.select_action(obs), inner=5)
    vision_ms = median_ms(lambda: backbone.encode_images(image), inner=5)
    tiny_patches, _ = backbone.encode_images(image)
    tiny_text, _ = backbone.encode_text(obs["task"])
    head_ms = median_ms(lambda: policy.expert.act(policy.adapter(tiny_patches, tiny_text)[0]), inner=5)
    bench.row(
        "LCLAA select_action end to end, 128^2 backbone",
        e2e_ms,
        "ms",
        baseline=vision_ms + head_ms,
        baseline_name="vision tower + adapter + expert head, called directly",
        max_ratio=1.3,
    )

    c_pela, c_lcbc = PELAConfig(device="cpu"), LCBCConfig(device="cpu")
    counts = {
        "lclaa": adapter,
        "pela": mlp([2 * d["embed_dim"], *c_pela.hidden_dims, c_pela.latent_dim]),
        "lcbc": torch.nn.ModuleList(
            [
                LCLAAAdapter.from_config(c_lcbc, d["image_dim"], d["text_dim"], c_lcbc.encoder_dim),
                mlp([c_lcbc.encoder_dim, c_lcbc.head_hidden_dim, 2]),
            ]
        ),
    }
    for name, module in counts.items():
        millions = sum(p.numel() for p in module.parameters()) / 1e6
        bench.row(
            f"{name.upper()} adapter parameters (M)",
            millions,
            "M",
            baseline=PAPER_PARAMS_M[name],
            baseline_name="paper Table 1",
            min_ratio=0.9,
            max_ratio=1.1,
        )
    bench.note(
        f"torch threads 1; LCLAA defaults H={cfg.hidden_dim}, M={cfg.num_queries}, B={cfg.num_blocks}, "
        f"heads {cfg.num_heads}, d_z {cfg.latent_dim}"
    )
    bench.finish()


def test_training_throughput_with_and_without_the_cache(bench, tmp_path, record_tiny):
    from lcla_data.augment import AugmentConfig, augment_dataset
    from lcla_data.dataset import open_dataset
    from models.backbones import save_tiny_backbone
    from models.policies.lclaa.configuration_lclaa import LCLAAConfig
    from models.train_config import TrainConfig
    from models.train_data import CachedFrames, Features, build_caches, make_loader, prepare_batch

    torch.set_num_threads(2)
    src = record_tiny(tmp_path / "rec", random_expert_seed=None, num_frames=120)
    root = augment_dataset(AugmentConfig(src=src, dst=tmp_path / "rec_aug", progress=False))
    path = save_tiny_backbone(
        tmp_path / "tiny128", "siglip", image_size=128, patch_size=16, hidden_size=192, num_layers=6, num_heads=3
    )
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    dataset = open_dataset(root)
    policy_cfg = LCLAAConfig(backbone=str(path), device="cpu")
    policy = make_policy(policy_cfg, ds_meta=dataset.meta)
    pre, _ = make_pre_post_processors(policy_cfg, dataset_stats=dataset.meta.stats)
    optimizer = torch.optim.AdamW(policy.get_optim_params(), lr=1e-4)
    keep = [policy_cfg.latent_key, "action", "observation.environment_state"]
    cfg = TrainConfig(batch_size=16, num_workers=0, cache_dir=tmp_path / "cache", progress=False)
    cfg.dataset.root = root
    views = list(policy_cfg.train_views)

    # Decoding is part of a step without the cache, so time the whole iteration including the loader.
    def loop_rate(data, features) -> float:
        loader = make_loader(data, cfg, shuffle=True, generator=torch.Generator().manual_seed(0))
        total, start = 0, time.perf_counter()
        for raw in loader:
            loss, logs = policy(prepare_batch(raw, pre, features, keep))
            loss.backward()
            optimizer.step()
            optimizer.zero_grad()
            total += len(raw["index"]) * logs["views"]
        return total / (time.perf_counter() - start)

    policy.train()
    decoded = loop_rate(dataset, Features({}))
    build_start = time.perf_counter()
    caches = build_caches(cfg, policy, views)
    build_s = time.perf_counter() - build_start
    assert len(caches) == len(views)
    cached = loop_rate(CachedFrames(dataset, keep), Features(caches))
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    bench.row(
        "training samples/s, embedding cache",
        cached,
        "samples/s",
        baseline=decoded,
        baseline_name="decoded frames + backbone",
        min_ratio=1.25,
    )
    bench.row("cache build, 5 views", build_s, "s", target="once per dataset and backbone")
    bench.row("peak RSS of the benchmark process", peak_mb, "MB")
    bench.note(
        "the cache removes video decoding and the vision tower; at paper widths on CPU the adapter's own "
        "forward/backward (12.7 M parameters, 5 views per frame) is most of what remains"
    )
    bench.note(
        f"{len(dataset)} frames x {len(views)} views, batch 16 frames, 128^2 backbone (hidden 192, 6 layers), "
        "LCLAA at paper widths, CPU, 2 threads"
    )
    bench.finish()
