"""``lcla-align-online``: a round lets the policy drive (beta-mixed with the expert), records what it visits as an
lcla dataset labelled by the frozen expert, aggregates it with the offline data, retrains from the offline
weights, evaluates, and a rerun skips every finished stage."""

from __future__ import annotations

import json

import numpy as np
import pytest
from policy_helpers import tiny_policy_config


@pytest.fixture(scope="module")
def offline_policy(backbone_dir, tmp_path_factory):
    """An untrained tiny LCLAA checkpoint (what lcla-train saves) as round 0."""
    import torch
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    torch.manual_seed(0)
    config = tiny_policy_config("lclaa", backbone_dir)
    out = tmp_path_factory.mktemp("online-offline") / "pretrained_model"
    get_policy_class("lclaa")(config).save_pretrained(out)
    for processor in make_pre_post_processors(config):
        processor.save_pretrained(out)
    return out


def _config(tmp_path, offline_policy, policy_dataset, **overrides):
    from lcla_data import schema
    from models.online import AlignOnlineConfig, OnlineConfig
    from recorders.sim.config import EnvConfig

    return AlignOnlineConfig(
        policy=offline_policy,
        dataset=policy_dataset,
        output_dir=tmp_path / "online",
        online=OnlineConfig(rounds=1, frames_per_round=30, beta0=0.5, **overrides),
        env=EnvConfig(
            start="random", image_size=(64, 64), episode_seconds=10 / schema.FPS, start_max_path_fraction=None
        ),  # 1 s episodes: no random start is finishable
        episodes_per_goal=1,
        protocols=["paper"],
        max_goals=1,
        batch_size=16,
        progress=False,
        final_episodes_per_goal=1,
        final_protocols=["paper"],
    )


@pytest.mark.slow
def test_a_round_records_the_visited_states_with_the_experts_labels_and_retrains(
    tmp_path, offline_policy, policy_dataset, caplog
):
    from lcla_data import schema
    from lcla_data.dataset import check_dataset, read_frames
    from models.online import run_online
    from recorders.expert import load_expert

    cfg = _config(tmp_path, offline_policy, policy_dataset)
    result = run_online(cfg)
    rounds = result["rounds"]
    assert [r["round"] for r in rounds] == [0, 1] and rounds[1]["beta"] == 0.5
    visited = tmp_path / "online" / "round1" / "visited_room_a"
    check_dataset(visited)  # the same schema and checks as any recording (lcla-dataset check)
    meta = json.loads((visited / schema.ROOM_META).read_text())
    assert meta["recording"]["extra"]["online"] == {"round": 1, "beta": 0.5, "policy": str(offline_policy.resolve())}
    frames = read_frames(visited, [schema.STATE, schema.ACTION, schema.latent_key(256)])
    expert = load_expert(None)
    assert len(frames[schema.STATE]) >= 30 and rounds[1]["frames_added"] == len(frames[schema.STATE])
    np.testing.assert_allclose(frames[schema.latent_key(256)], expert.encode(frames[schema.STATE], 256), atol=1e-5)
    np.testing.assert_allclose(frames[schema.ACTION], expert.act(frames[schema.STATE]), atol=1e-5)
    offline = json.loads((policy_dataset / "meta" / "info.json").read_text())["total_frames"]
    assert rounds[1]["aggregate_frames"] == offline + rounds[1]["frames_added"]
    assert (tmp_path / "online" / "round1" / "visited_room_a_aug" / "meta" / "info.json").is_file()
    assert (
        tmp_path / "online" / "round1" / "train" / "checkpoints" / "last" / "pretrained_model" / "model.safetensors"
    ).is_file()
    table = (tmp_path / "online" / "online.md").read_text()
    assert "| 1 | 0.5 |" in table and "| offline LCLA (round 0) | paper |" in table
    assert "| LCLA-online (round 1) | paper |" in table and set(result["final"]) == {0, 1}

    again = run_online(cfg)  # every stage finished: skipped, the same table
    assert again["table"].split("On-policy compute")[0] == result["table"].split("On-policy compute")[0]

    from huggingface_hub import ModelCard

    from models.online import ship_online

    shipped = ship_online(rounds[1], result["final"][1], result["table"], destination=tmp_path / "shipped")
    rows = json.loads((shipped / "eval_results.json").read_text())
    assert rows["complete"] and list(rows["protocols"]["paper"]) == ["lclaa-online"]
    assert rows["protocols"]["paper"]["lclaa-online"]["source"] == str(shipped.resolve())
    card = ModelCard.load(shipped / "README.md")
    assert card.data.eval_results and "On-policy alignment" in card.text

    # One more round extends the finished run: round 1 is not redone, round 2's caches start from round 1's.
    stages = {p.name: p.read_bytes() for p in (tmp_path / "online" / "stages").iterdir()}
    cfg.online.rounds = 2
    with caplog.at_level("INFO", logger="models.embeddings.build"):  # seed_from_prefix logs the copy
        extended = run_online(cfg)
    assert [r["round"] for r in extended["rounds"]] == [0, 1, 2] and extended["rounds"][2]["beta"] == 0.25
    assert extended["rounds"][1]["checkpoint"] == rounds[1]["checkpoint"]
    assert all((tmp_path / "online" / "stages" / name).read_bytes() == data for name, data in stages.items())
    copied = rounds[1]["aggregate_frames"]
    assert f"{copied} of {extended['rounds'][2]['aggregate_frames']} frames copied from the prefix cache" in caplog.text


def test_room_b_is_never_a_training_room(tmp_path, offline_policy, policy_dataset):
    from models.online import check

    with pytest.raises(ValueError, match=r"^online.rooms: found \['room_a', 'room_b'\]; expected training rooms"):
        check(_config(tmp_path, offline_policy, policy_dataset, rooms=["room_a", "room_b"]))
