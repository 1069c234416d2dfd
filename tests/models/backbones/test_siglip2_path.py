"""The researcher's GPU path, on CPU: a SigLIP2-base-sized random model (768 wide, 196 patches of a 224^2 image in
16^2 patches, MLP 3072, 64 text positions, Gemma's tokenizer made offline, ``model_type: siglip`` as
``google/siglip2-base-patch16-224`` ships) saved as a snapshot, then ``load_backbone``, the embedding cache, one
``lcla-train`` step of each policy and one ``lcla-eval`` episode; the same for a (tiny) SigLIP and CLIP snapshot.

All twelve layers per tower (SigLIP2 base's real depth, 179 M parameters): the model's own init, its forward on
every cached frame and every eval step are what a GPU user's first run does; on a CPU that costs about 0.5-4 s a
frame (two cores, quiet to loaded), so its recording is two 20-frame episodes, not three."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from lcla_data import schema

TINY = {
    "lclaa": [
        "--policy.hidden_dim=32",
        "--policy.num_heads=2",
        "--policy.num_queries=2",
        "--policy.num_blocks=1",
        "--policy.score_hidden_dim=32",
    ],
    "pela": ["--policy.hidden_dims=[64,64]"],
    "lcbc": [
        "--policy.hidden_dim=32",
        "--policy.num_heads=2",
        "--policy.num_queries=2",
        "--policy.num_blocks=1",
        "--policy.score_hidden_dim=32",
        "--policy.encoder_dim=32",
        "--policy.head_hidden_dim=16",
    ],
}


@pytest.fixture(scope="session")
def recording(build_once, record_tiny):
    """Three 20-frame episodes of Room A by the shipped expert (its latents are what the policies align to), recorded
    once for every worker (read-only)."""

    def build(directory):
        record_tiny(directory / "rec", random_expert_seed=None, num_frames=60)

    return build_once("siglip2-path", build) / "rec"


@pytest.fixture(scope="session")
def short_recording(build_once, record_tiny):
    """Two 20-frame episodes of Room A (the base-sized model's: see the module docstring), once (read-only)."""

    def build(directory):
        record_tiny(directory / "rec", random_expert_seed=None, num_frames=40)

    return build_once("siglip2-base", build) / "rec"


def _snapshot(kind, directory):
    from models.backbones import save_tiny_backbone
    from models.backbones.tiny import save_siglip2_base_sized

    if kind == "siglip2-base-sized":
        return save_siglip2_base_sized(directory / "siglip2-base-sized")  # all 12 layers
    return save_tiny_backbone(directory / kind, kind, image_size=32, patch_size=8)


EXPECTED = {  # kind -> (identity, label, (N, D_img, D_txt, D), text preprocessing)
    "siglip2-base-sized": (
        "siglip2",
        "SigLIP2 (siglip2-base-sized)",
        (196, 768, 768, 768),
        {"max_length": 64, "padding": "max_length", "padding_side": "right", "lowercase": True},
    ),
    "siglip": (
        "siglip",
        "SigLIP (siglip)",
        (16, 32, 32, 32),
        {"max_length": 16, "padding": "max_length", "padding_side": "right", "lowercase": False},
    ),
    "clip": (
        "clip",
        "CLIP (clip)",
        (16, 32, 32, 32),
        {"max_length": 16, "padding": "longest", "padding_side": "right", "lowercase": False},
    ),
}


@pytest.mark.slow
@pytest.mark.parametrize("kind", list(EXPECTED))
def test_snapshot_loads_caches_trains_every_policy_and_evaluates(kind, request, tmp_path):
    from models.backbones import load_backbone
    from models.embeddings.cache import EmbeddingCache
    from models.eval.evaluate import main as lcla_eval
    from models.train import main as lcla_train

    recording = request.getfixturevalue("short_recording" if kind == "siglip2-base-sized" else "recording")
    snapshot = _snapshot(kind, tmp_path)
    backbone = load_backbone(snapshot)
    identity, label, dims, text = EXPECTED[kind]
    assert (backbone.identity, backbone.label) == (identity, label)
    d = backbone.dims
    assert (d.num_patches, d.image_dim, d.text_dim, d.embed_dim) == dims and backbone.text.as_dict() == text

    # The embedding cache at the path lcla-train reads (--cache_dir/<view>/<fingerprint>), rows equal to the backbone.
    camera = schema.image_key()
    directory = tmp_path / "cache" / camera / backbone.fingerprint()[:16]
    cache = EmbeddingCache.build_or_open(recording, camera, backbone, directory=directory, batch_size=8, progress=False)
    assert cache.cached and cache.patches.shape[1:] == (dims[0], dims[1])
    from lcla_data.dataset import open_dataset

    frame = open_dataset(recording, require=[camera])[5][camera]
    np.testing.assert_allclose(
        cache.patches[5].astype(np.float32), backbone.encode_images(frame)[0][0].numpy(), atol=0.1, rtol=0.05
    )  # stored as float16, frames decoded by another path
    if text["lowercase"]:  # SigLIP2 reads the prompt as it was trained: lower-cased
        torch.testing.assert_close(
            cache.text_features(["Go to the green sofa"])[0], backbone.encode_text(["go to the green sofa"])[0]
        )

    for policy_type in ("lclaa", "pela", "lcbc"):
        out = tmp_path / "train" / policy_type
        lcla_train(
            [
                f"--policy.type={policy_type}",
                f"--policy.backbone={snapshot}",
                *TINY[policy_type],
                f"--dataset.root={recording}",
                f"--output_dir={out}",
                "--steps=1",
                "--batch_size=8",
                "--num_workers=0",
                "--progress=false",
                f"--cache_dir={tmp_path / 'cache'}",
                "--allow_single_view=true",
            ]
        )  # the camera view only: the one cached above
        assert (out / "checkpoints" / "last" / "pretrained_model" / "model.safetensors").is_file()

    eval_out = tmp_path / "eval"
    lcla_eval(
        [
            f"--policy.path={tmp_path / 'train' / 'lclaa'}",
            "--episodes_per_goal=1",
            "--max_goals=1",
            "--rooms=[room_a]",
            "--env.image_size=[64,64]",
            "--env.episode_seconds=0.4",
            "--num_envs=1",
            "--workers=1",
            "--progress=false",
            f"--output_dir={eval_out}",
        ]
    )
    results = json.loads((eval_out / "main" / "results.json").read_text())
    row = results["protocols"]["paper"]["lclaa"]
    assert row["room_a"]["episodes"] == 1 and row["device"] == "CPU"
