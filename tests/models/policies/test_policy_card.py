"""The model card of a policy ``lcla-train`` wrote: architecture, d_z, backbone and expert hashes, the
training settings, its parameter count and, from an ``lcla-eval`` results file, its ``model-index``."""

from __future__ import annotations

import json

import pytest
from policy_helpers import tiny_policy_flags

pytestmark = pytest.mark.slow  # the module fixture trains a policy (lcla-train, in process)


@pytest.fixture(scope="module")
def trained(backbone_dir, policy_dataset, tmp_path_factory):
    from models.train import main

    out = tmp_path_factory.mktemp("lcla-card-train") / "pela"
    main(
        [
            "--policy.type=pela",
            f"--policy.backbone={backbone_dir}",
            *tiny_policy_flags("pela"),
            f"--dataset.root={policy_dataset}",
            f"--output_dir={out}",
            "--batch_size=8",
            "--num_workers=0",
            "--steps=2",
            "--epochs=1",
            "--progress=false",
            "--cache=false",
        ]
    )
    return out


def test_policy_card_carries_its_checkpoints_numbers(trained):
    from huggingface_hub import ModelCard
    from safetensors.torch import load_file

    from hub_cards.models import policy_card, pretrained_dir

    directory = pretrained_dir(trained)
    config = json.loads((directory / "config.json").read_text())
    parsed = ModelCard(policy_card(trained).content)
    count = sum(t.numel() for t in load_file(directory / "model.safetensors").values())
    assert f"{count:,} trainable parameters" in parsed.text
    assert f"**d_z:** {config['latent_dim']}" in parsed.text
    assert config["expert_hash"] in parsed.text and config["backbone_hash"] in parsed.text
    train = json.loads((directory / "lcla_train_config.json").read_text())
    assert f"`{train['train']['dataset']['root']}`" in parsed.text
    assert parsed.data.eval_results is None and "Not evaluated here" in parsed.text


def test_policy_card_model_index_holds_the_eval_rows_of_this_policy(trained, tmp_path):
    from huggingface_hub import ModelCard

    from hub_cards.models import policy_card

    # The shape lcla-eval's main suite writes (results.json): protocol -> agent -> room summaries.
    rows = {
        "pela": {
            "source": str(trained),
            "room_a": {"success_rate": 0.5, "spl": 0.41, "collision_rate": 0.25},
            "room_b": {"success_rate": 0.125, "spl": 0.1, "collision_rate": 0.5},
            "inference_ms": {"total": 3.25, "backbone": 2.0, "adapter": 1.0, "head": 0.25},
        },
        "expert": {"source": "expert", "room_a": {"success_rate": 1.0, "spl": 0.99, "collision_rate": 0.0}},
    }
    results = tmp_path / "results.json"
    results.write_text(json.dumps({"suite": "main", "complete": True, "protocols": {"random": rows}}))
    parsed = ModelCard(policy_card(trained, results).content)
    found = {(r.dataset_type, r.metric_type): r.metric_value for r in parsed.data.eval_results}
    for room in ("room_a", "room_b"):
        for metric, value in rows["pela"][room].items():
            assert found[(f"lcla/{room}", metric)] == value
    assert "| random | room_a | 0.500 | 0.410 | 0.250 | 3.25 |" in parsed.text


def test_an_eval_json_without_this_policy_is_refused_in_one_line(trained, tmp_path):
    from hub_cards.models import policy_card

    results = tmp_path / "results.json"
    results.write_text(
        json.dumps({"suite": "main", "complete": True, "protocols": {"random": {"lclaa": {"source": "elsewhere"}}}})
    )
    with pytest.raises(ValueError, match=r"^eval_json: no row for policy 'pela'"):
        policy_card(trained, results)
