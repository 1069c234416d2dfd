"""``lcla-demo`` (models/demo.py): the whole pipeline, shrunk: record, augment, train the three policies a few
steps (and a stock LeRobot ACT two ``lerobot-train`` steps), evaluate all five in both rooms, the main table,
the JSON and an .rrd per room."""

from __future__ import annotations

import json

import pytest


@pytest.mark.slow
def test_pipeline_demo_end_to_end(tmp_path):
    from models.demo import main

    out = tmp_path / "demo"
    main(
        [
            "--output_dir",
            str(out),
            "--num_frames",
            "300",
            "--image_size",
            "[64,64]",
            "--steps",
            "2",
            "--episodes_per_goal",
            "1",
            "--max_goals",
            "1",
            "--rerun_episodes",
            "1",
            "--batch_size",
            "8",
            "--stock_policies",
            "[act]",
            "--stock_steps",
            "2",
            "--progress",
            "false",
        ]
    )
    summary = json.loads((out / "summary.json").read_text())
    assert "UNTRAINED" in summary["backbone_note"] or "shipped" in summary["backbone_note"]
    assert set(summary["checkpoints"]) == {"lclaa", "pela", "lcbc"}
    assert set(summary["stock_checkpoints"]) == {"act"} and summary["stock_steps"] == 2
    assert {"record+augment", "train/lclaa", "train/pela", "train/lcbc", "train/stock_act", "eval", "total"} <= set(
        summary["seconds"]
    )
    from lcla_data import schema
    from lcla_data.dataset import read_meta

    assert read_meta(summary["dataset"], schema.ROOM_META)["recording"]["env"]["start"] == "random"  # issue 8, item 6
    results = json.loads((out / "eval" / "main" / "results.json").read_text())
    rows = results["protocols"]["paper"]
    assert set(rows) == {"expert", "lclaa", "pela", "lcbc", "stock_act"}
    assert all(rows[k]["room_a"]["episodes"] == 1 and rows[k]["room_b"]["episodes"] == 1 for k in rows)
    table = (out / "eval" / "main" / "table.md").read_text()
    assert table.count("| LCLA |") == 2  # ours and the paper's
    assert table.count("| ACT (stock LeRobot) |") == 2  # ours and the paper's (all "--")
    assert len(summary["recordings"]) == 2 and all((out / "eval" / "main").glob("eval_room_*.rrd"))
    from huggingface_hub import DatasetCard, ModelCard

    cards = summary["cards"]
    assert len(cards) == 5  # both datasets and the three policies
    assert DatasetCard.load(cards[0]).data.to_dict() and ModelCard.load(cards[-1]).data.to_dict()
    lcbc_card = out / "train" / "lcbc" / "checkpoints" / "last" / "pretrained_model" / "README.md"
    assert "model-index" in lcbc_card.read_text()
