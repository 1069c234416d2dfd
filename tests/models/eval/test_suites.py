"""The suites besides ``main``, each writing its own table next to the paper's (tiny checkpoints, short episodes)."""

from __future__ import annotations

import json

import pytest
from eval_helpers import short_env


def _run(tmp_path, suite, **fields):
    from models.eval.evaluate import LclaEvalConfig, run_eval

    cfg = LclaEvalConfig(
        suite=suite, episodes_per_goal=1, max_goals=1, env=short_env(6), output_dir=tmp_path, progress=False, **fields
    )
    results = run_eval(cfg)
    return results, (tmp_path / suite / "table.md").read_text()


@pytest.mark.slow
def test_robustness_covers_the_light_levels_and_camera_heights_and_skips_absent_checkpoints(
    tmp_path, policy_checkpoints, caplog
):
    results, table = _run(
        tmp_path, "robustness", policies=[str(policy_checkpoints["lclaa"]), str(tmp_path / "no_such_checkpoint")]
    )
    (entry,) = results["protocols"]["paper"].values()
    row = entry["conditions"]
    assert list(row) == ["very_low", "low", "default", "high", "very_high", "camera_-0.2", "camera_+0.2"]
    assert "skipping" in caplog.text and "no_such_checkpoint" in caplog.text
    assert "| camera_+0.2 |" in table and "LCLA in Room B" in table
    lines = [json.loads(x) for x in (tmp_path / "robustness" / "episodes.jsonl").read_text().splitlines()]
    assert {x["condition"] for x in lines} == set(row) and all(x["room"] == "room_b" for x in lines)


def test_latent_dim_and_noise_tables_stand_beside_the_papers(tmp_path, policy_checkpoints):
    results, table = _run(tmp_path, "latent-dim", policies=[str(policy_checkpoints["lclaa"])])
    assert set(results["protocols"]["paper"]) == {"256"}
    assert "| 256 |" in table and "| 80.5 | 0.804 |" in table and "| 128 | -- | -- | 47.0 |" in table
    results, table = _run(tmp_path, "noise", noise_sigmas=[0.0, 2.0], rooms=["room_a"])
    assert set(results["protocols"]["paper"]["room_a"]) == {"0.0", "2.0"}
    assert "| 2 |" in table and "| 88.0 |" in table  # the paper's SR at sigma 2
