"""The results preset's stages: a finished stage is skipped after its stored config is checked, a different config
stops with one line naming the stage and field, and a killed stage (no marker) runs again."""

from __future__ import annotations

import json

import pytest


def test_a_finished_stage_is_skipped_and_its_result_returned(tmp_path):
    from models.results import Stages

    calls = []
    first = Stages(tmp_path).run("train/lclaa", {"epochs": 3}, lambda: calls.append(1) or {"checkpoint": "c"})
    again = Stages(tmp_path)
    assert again.run("train/lclaa", {"epochs": 3}, lambda: calls.append(2) or {"checkpoint": "other"}) == first
    assert calls == [1] and again.skipped == ["train/lclaa"]
    assert json.loads((tmp_path / "train__lclaa.json").read_text())["config"] == {"epochs": 3}


def test_a_stage_finished_with_another_config_is_refused_in_one_line(tmp_path):
    from models.results import StageMismatch, Stages

    Stages(tmp_path).run("record", {"frames": 16000, "env": {"seed": 0}}, lambda: {"frames": 16003})
    expected = r"stage 'record' finished with another config \(env.seed: stored 0, now 1\)"
    with pytest.raises(StageMismatch, match=expected):
        Stages(tmp_path).run("record", {"frames": 16000, "env": {"seed": 1}}, lambda: {})


def test_a_stage_that_raised_leaves_no_marker_and_runs_again(tmp_path):
    from models.results import Stages

    def killed():
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        Stages(tmp_path).run("eval/pela", {}, killed)
    assert not list(tmp_path.glob("*.json*"))
    assert Stages(tmp_path).run("eval/pela", {}, lambda: {"ok": True}) == {"ok": True}


def test_the_presets_are_named_dataclasses_and_results_scales_lclaa_and_lcbc_alike():
    from models.results import PRESETS

    results = PRESETS["results"]
    assert results.episodes_per_goal >= 10 and set(results.protocols) == {"paper", "random"}
    assert results.max_goals is None  # every goal
    assert results.policy_args["lclaa"] == results.policy_args["lcbc"]


def test_shipped_policy_names_resolve_to_their_folders(tmp_path, monkeypatch):
    import models.shipped as shipped
    from models.eval.checkpoints import resolve_checkpoint

    monkeypatch.setattr(shipped, "SHIPPED_POLICIES", tmp_path)
    (tmp_path / "lclaa-results").mkdir()
    (tmp_path / "lclaa-results" / "config.json").write_text("{}")
    (tmp_path / "lclaa-results" / shipped.EVAL_RESULTS).write_text(
        json.dumps({"protocols": {"paper": {"lclaa": {"room_a": {"success_rate": 0.5}}}}})
    )
    assert resolve_checkpoint("lclaa-results") == tmp_path / "lclaa-results"
    assert resolve_checkpoint("nope") == shipped.Path("nope")
    assert shipped.shipped_rows("paper") == {"lclaa": {"room_a": {"success_rate": 0.5}}}


def test_every_shipped_policy_is_whole_carries_its_evaluation_and_shows_in_the_demo_table():
    import models.shipped as shipped
    from lcla_data.files import check_safetensors
    from models.demo import shipped_table

    names = shipped.shipped_policy_names()
    assert {"lclaa-results", "pela-results", "lcbc-results"} <= set(names)
    table = shipped_table("paper")
    for name in names:
        folder = shipped.SHIPPED_POLICIES / name
        check_safetensors(folder / "model.safetensors")
        assert (folder / "README.md").is_file() and not (folder / "training_state").exists()
        rows = json.loads((folder / shipped.EVAL_RESULTS).read_text())
        assert rows["complete"] and rows["episodes_per_goal"] >= 10 and set(rows["protocols"]) == {"paper", "random"}
        for row in rows["protocols"]["paper"].values():
            assert row["source"].endswith(f"checkpoints/{name}")  # its own rows, not another checkpoint's
            assert f"{100 * row['room_a']['success_rate']:.1f}" in table


@pytest.mark.parametrize("suite", ["main", "latent-dim", "robustness"])
def test_every_evaluation_stage_of_the_presets_passes_lcla_evals_flag_checks(suite, tmp_path):
    """make results and make results-ablations build each evaluation's config themselves: lcla-eval's own flag checks
    accept it (the Room-B suites refused the Room-B-only --rooms the ablations passed, after an hour of training)."""
    from models.demo import PipelineConfig
    from models.eval.preflight import check_flags
    from models.results import PRESETS, eval_config

    cfg = PipelineConfig(preset="results", protocols=["paper"])
    eval_cfg = eval_config(tmp_path, "x", ["a", "b"], PRESETS["results"], cfg, suite=suite)
    check_flags(eval_cfg)
    assert eval_cfg.suite == suite and eval_cfg.protocols == ["paper"] and eval_cfg.resume


def test_the_expert_v1_control_evaluates_in_v1s_world_which_lcla_evals_expert_check_accepts(tmp_path):
    """Part 2's control (expert v1, no pursuit hint) records, trains and evaluates in V0_WORLD: lcla-eval's checks
    accept expert v1 there and refuse it in the default world the main evaluation uses."""
    from models.demo import PipelineConfig
    from models.eval.checkpoints import check_expert_world, check_policy
    from models.eval.preflight import check_flags
    from models.results import PRESETS, eval_config
    from recorders.expert.checkpoint import ExpertCheckpointError
    from recorders.sim.config import V0_WORLD

    cfg = PipelineConfig(preset="results", protocols=["paper"])
    assert cfg.expert_v1_control
    control = eval_config(tmp_path, "control_v1", ["expert:v1", "b"], PRESETS["results"], cfg, world=dict(V0_WORLD))
    check_flags(control)
    assert all(getattr(control.env, k) == v for k, v in V0_WORLD.items())
    v1 = check_policy("expert:v1")
    check_expert_world(v1, control.env)
    with pytest.raises(ExpertCheckpointError, match="path_hint"):
        check_expert_world(v1, eval_config(tmp_path, "main", ["expert:v1"], PRESETS["results"], cfg).env)


def test_the_report_shows_the_backbones_goal_probe_from_its_probe_json(tmp_path):
    """docs/results.md sets the backbone's own probe (top-1 of the goal prompts per room and light) beside the
    policies; a backbone without probe.json adds no section."""
    from models.backbones.loading import resolve_snapshot
    from models.results_report import backbone_probe_section

    backbone = resolve_snapshot("lcla-tiny")
    probe = json.loads((backbone / "probe.json").read_text())
    lines = backbone_probe_section({"backbone": str(backbone)})
    rows = [line for line in lines if line.startswith("| Room")][1:]
    assert len(rows) == len(probe["rows"]) > 0
    first = probe["rows"][0]
    assert f"| {100 * first['top1']:.1f} |" in rows[0] and f"| {100 * first['chance']:.1f} |" in rows[0]
    assert backbone_probe_section({"backbone": str(tmp_path)}) == []


def test_the_reading_of_the_measurements_prints_a_claim_only_where_its_numbers_hold():
    """docs/results.md's sentences come from the run: 'the size of the error is not what fails' appears only when the
    expert with the policy's latent error still succeeds (>= 90 %) while the policy does not (< 80 %)."""
    from models.results_report import reading_section

    def rows(sr: float) -> dict:
        return {room: {"success_rate": sr, "episodes": 10} for room in ("room_a", "room_b")}

    protocols = {"paper": {"lclaa": rows(0.3), "expert": rows(1.0)}}

    def text(noise_sr: float) -> str:
        summary = {"analysis": {"latent_noise": {"lclaa": {"sigma": 0.5, "sr": {"paper": rows(noise_sr)}}}}}
        return "\n".join(reading_section(summary, protocols))

    assert "leaves the expert at 95.0 / 95.0 %, where LCLA (LCLAA) itself reaches 30.0 / 30.0 %" in text(0.95)
    assert "is not what fails" in text(0.95) and "is not what fails" not in text(0.5)


def test_the_reading_calls_the_data_curve_flat_and_the_control_no_closer_only_from_their_numbers(tmp_path):
    """The data-scale and expert-v1 sentences compare like for like and conclude only where the numbers say so."""
    from models.results_report import reading_section

    def rows(a: float, b: float) -> dict:
        return {"room_a": {"success_rate": a, "episodes": 10}, "room_b": {"success_rate": b, "episodes": 10}}

    def results(name: str, **policies) -> str:
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps({"protocols": {"paper": policies}}))
        return str(path)

    protocols = {"paper": {"lclaa": rows(0.3, 0.3), "expert": rows(1.0, 1.0)}}

    def text(quarter: float, aligned_v1: float) -> str:
        analysis = {
            "scale": {"0.25": {"results": results(f"q{quarter}", lclaa=rows(quarter, 0.3))}},
            "expert_v1": {"results": results(f"c{aligned_v1}", expert=rows(0.5, 0.5), lclaa=rows(aligned_v1, 0.1))},
        }
        return "\n".join(reading_section({"analysis": analysis}, protocols))

    assert "0.25: 25.0 / 30.0 %; 1: 30.0 / 30.0 %: flat within 5 points" in text(0.25, 0.05)
    assert "flat within" not in text(0.05, 0.05)
    assert "20 % of its expert's SR (aligned to v5, on the same seeds: 30 %): removing the hint" in text(0.25, 0.1)
    assert "removing the hint" not in text(0.25, 0.4)
