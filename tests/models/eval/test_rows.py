"""Which row a checkpoint gets: keyed by checkpoint (two LCLAA checkpoints, two SigLIP-family backbones: two rows),
labelled readably (a SigLIP2 checkpoint of model_type siglip is SigLIP2), marked where it reads the privileged
state, and the main table's title naming the device the run timed on."""

from __future__ import annotations

import json
import logging
import shutil

import pytest
from eval_helpers import TINY, short_env

from lcla_data import schema


def _eval(tmp_path, suite, policies, **fields):
    from models.eval.evaluate import LclaEvalConfig, run_eval

    cfg = LclaEvalConfig(
        suite=suite,
        policies=[str(p) for p in policies],
        episodes_per_goal=1,
        max_goals=1,
        env=short_env(4),
        output_dir=tmp_path,
        progress=False,
        **fields,
    )
    return run_eval(cfg), (tmp_path / suite / "table.md").read_text()


def _lclaa_over(backbone_dir, out):
    """An untrained tiny LCLAA checkpoint over ``backbone_dir`` (what lcla-train saves), at ``out``."""
    import torch
    from lerobot.configs import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class

    import models.policies  # noqa: F401  (registers the types)

    torch.manual_seed(0)
    config = PreTrainedConfig.get_choice_class("lclaa")(backbone=str(backbone_dir), device="cpu", **TINY["lclaa"])
    get_policy_class("lclaa")(config).save_pretrained(out)
    return out


def test_two_lclaa_checkpoints_are_two_rows_with_readable_labels(tmp_path, policy_checkpoints):
    first = policy_checkpoints["lclaa"]
    second = shutil.copytree(first, tmp_path / "lclaa_b" / "pretrained_model")
    results, table = _eval(tmp_path, "main", [first, second], rooms=["room_a"])
    rows = results["protocols"]["paper"]
    assert set(rows) == {f"lclaa:{first}", f"lclaa:{second}"}
    assert {r["source"] for r in rows.values()} == {str(first), str(second)}
    assert all(r["policy"] == "lclaa" for r in rows.values())
    ours = table.split("**Paper")[0]
    assert "| LCLA [lclaa] |" in ours and "| LCLA [lclaa_b] |" in ours


def test_one_checkpoint_per_policy_keeps_the_policy_name_as_its_key(tmp_path, policy_checkpoints):
    results, table = _eval(tmp_path, "main", ["expert", policy_checkpoints["pela"]], rooms=["room_a"])
    assert set(results["protocols"]["paper"]) == {"expert", "pela"}
    assert "| PELA |" in table.split("**Paper")[0]


def test_the_main_table_title_names_the_device_of_the_run(tmp_path, policy_checkpoints):
    from models.eval.tables import main_table

    results, table = _eval(tmp_path, "main", [policy_checkpoints["pela"]], rooms=["room_a"])
    assert results["protocols"]["paper"]["pela"]["device"] == "CPU"
    assert "inference ms per batched step, CPU)" in table
    row = {**results["protocols"]["paper"]["pela"], "device": "CUDA (NVIDIA H100 80GB HBM3)"}
    title = main_table({"pela": row}, "paper").splitlines()[0]
    assert title.endswith("CUDA (NVIDIA H100 80GB HBM3))**") and "CPU" not in title


def test_a_stock_policy_fed_the_privileged_state_is_marked(policy_checkpoints):
    import torch
    from lerobot.configs import FeatureType, PolicyFeature

    from models.eval.stock import StockPolicyAgent
    from models.eval.suites import _main_row
    from models.eval.tables import main_table

    class Config:
        type = "act"
        input_features = {
            schema.image_key(): PolicyFeature(type=FeatureType.VISUAL, shape=(3, 64, 64)),
            schema.STATE: PolicyFeature(type=FeatureType.ENV, shape=(159,)),
        }

    class Policy(torch.nn.Module):
        config = Config()

    agent = StockPolicyAgent(Policy(), None, None)
    assert agent.reads_privileged_state
    summary = {"success_rate": 1.0, "spl": 1.0, "collision_rate": 0.0}
    table = main_table({"stock_act": {**_main_row("ckpt", "stock_act", agent), "room_a": summary}}, "paper")
    assert "| ACT (stock LeRobot) [privileged state] |" in table.split("**Paper")[0]
    assert "fed the simulator's privileged state" in table


def test_backbones_suite_keys_rows_by_checkpoint_and_labels_siglip2_by_its_snapshot(tmp_path, policy_checkpoints):
    from models.backbones import save_tiny_backbone

    siglip2 = save_tiny_backbone(tmp_path / "bb" / "siglip2-fixed", "siglip", tokenizer="gemma")  # model_type siglip
    other = _lclaa_over(siglip2, tmp_path / "lclaa_siglip2" / "pretrained_model")
    results, table = _eval(tmp_path, "backbones", [policy_checkpoints["lclaa"], other])
    rows = results["protocols"]["paper"]
    assert set(rows) == {str(policy_checkpoints["lclaa"]), str(other)}  # one row each: nothing overwritten
    assert {r["identity"] for r in rows.values()} == {"siglip", "siglip2"}
    assert rows[str(other)]["label"] == "SigLIP2 (siglip2-fixed)"
    assert "| SigLIP2 (siglip2-fixed) | default |" in table and "| 80.5 | 0.804 |" in table  # the paper's SigLIP2
    assert "| SigLIP (siglip) | default |" in table and "| 77.1 | 0.765 |" in table  # the paper's SigLIP
    lines = [json.loads(x) for x in (tmp_path / "backbones" / "episodes.jsonl").read_text().splitlines()]
    assert {x["source"] for x in lines} == set(rows)


def test_robustness_skips_a_checkpoint_whose_backbone_is_missing(tmp_path, policy_checkpoints, caplog):
    orphan = shutil.copytree(policy_checkpoints["lclaa"], tmp_path / "orphan" / "pretrained_model")
    config = json.loads((orphan / "config.json").read_text())
    (orphan / "config.json").write_text(json.dumps({**config, "backbone": str(tmp_path / "no_such_backbone")}))
    with caplog.at_level(logging.WARNING):
        results, _ = _eval(tmp_path, "backbones", [orphan, policy_checkpoints["lclaa"]])
    assert "skipping" in caplog.text and "no_such_backbone" in caplog.text
    assert set(results["protocols"]["paper"]) == {str(policy_checkpoints["lclaa"])}


@pytest.mark.parametrize(
    "path, label",
    [
        ("outputs/train/lclaa_siglip2/checkpoints/last/pretrained_model", "lclaa_siglip2"),
        ("outputs/train/run3", "run3"),
    ],
)
def test_a_checkpoint_label_is_its_run_directory(path, label):
    from models.eval.suites import _checkpoint_label

    assert _checkpoint_label(path) == label


def test_a_distributed_run_times_two_checkpoints_of_one_policy_apart():
    from models.eval.distributed import merged_timings

    def task(rate, ms, source):
        row = {
            "policy": "lclaa",
            "source": source,
            "episodes_per_s": {"room_a": rate},
            "inference_ms": {"total": ms},
            "inference_rows_per_call": 8.0,
        }
        lines = [{"policy": "lclaa", "source": source, "protocol": "paper", "room": "room_a"}] * 2
        return {"protocols": {"paper": {f"lclaa:{source}": row}}}, lines

    merged = merged_timings([task(2.0, 10.0, "a"), task(4.0, 30.0, "b")])["protocols"]["paper"]
    assert merged["lclaa:a"]["episodes_per_s"]["room_a"] == pytest.approx(2.0)  # its own episodes only
    assert merged["lclaa:b"]["inference_ms"]["total"] == pytest.approx(30.0)
