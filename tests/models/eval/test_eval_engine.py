"""``lcla-eval`` on the engine (``models.eval.distributed``): two tasks of datatrove's local executor play their
shares of the (policy, room, protocol, goal) job groups, and the merge writes the ``results.json`` and
``episodes.jsonl`` of a one-process run with the same seeds."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest
from eval_helpers import short_env

TIMINGS = ("episodes_per_s", "inference_ms", "inference_rows_per_call")  # measured, so never equal between runs


def _metrics(results: dict) -> dict:
    rows = {
        p: {k: {f: v for f, v in row.items() if f not in TIMINGS} for k, row in rs.items()}
        for p, rs in results["protocols"].items()
    }
    return {**{k: v for k, v in results.items() if k != "protocols"}, "protocols": rows}


def test_job_groups_are_dealt_round_robin_over_the_tasks_in_suite_order():
    from models.eval.distributed import JobShare
    from recorders.episodes import EpisodeJob

    block = [EpisodeJob(goal=g, seed=i, prompt="", index=i) for g in ("a", "b", "c") for i in range(2)]
    shares = [JobShare(rank, 2) for rank in range(2)]
    taken = [[s.take(block) for s in shares] for _ in range(2)]  # two blocks, in the same order in every task
    assert taken[0][0] == {("a", 0), ("a", 1), ("c", 0), ("c", 1)} and taken[0][1] == {("b", 0), ("b", 1)}
    assert taken[1][0] == {("b", 0), ("b", 1)}  # the count runs on across blocks: groups 3, 4, 5
    assert all(not (a & b) for a, b in taken) and all(len(a | b) == 6 for a, b in taken)


@pytest.mark.slow
def test_two_local_tasks_merge_into_the_results_and_episodes_of_one_process(tmp_path):
    from lcla_data.engine import ExecutorConfig
    from models.eval.evaluate import LclaEvalConfig, run_eval

    # one env, one worker: every policy call has one row, so its rounding is the same however the run is cut
    cfg = LclaEvalConfig(
        policies=["expert"],
        episodes_per_goal=2,
        max_goals=2,
        rooms=["room_a", "room_b"],
        protocols=["paper", "random"],
        num_envs=1,
        workers=1,
        progress=False,
        env=short_env(6, start_max_path_fraction=None),  # 6 steps: no start that far
        output_dir=tmp_path / "one",
    )
    one = run_eval(cfg)
    two = run_eval(replace(cfg, output_dir=tmp_path / "two", executor=ExecutorConfig(tasks=2, workers=2)))
    a, b = tmp_path / "one" / "main", tmp_path / "two" / "main"
    assert (b / "episodes.jsonl").read_text() == (a / "episodes.jsonl").read_text()
    assert len((b / "episodes.jsonl").read_text().splitlines()) == 2 * 2 * 2 * 2
    stored = json.loads((b / "results.json").read_text())
    assert stored == two and stored["complete"] is True and stored["resumed_episodes"] == 0
    assert _metrics(stored) == _metrics(one)
    assert stored["protocols"]["paper"]["expert"]["episodes_per_s"]["room_a"] > 0  # the tasks' timings
    assert sorted(p.name for p in b.iterdir()) == sorted(p.name for p in a.iterdir())  # tasks/ removed


def test_the_noise_suite_refuses_to_be_split_between_tasks(tmp_path):
    from lcla_data.engine import ExecutorConfig
    from models.eval.evaluate import LclaEvalConfig, run_eval

    cfg = LclaEvalConfig(suite="noise", output_dir=tmp_path, executor=ExecutorConfig(tasks=2))
    with pytest.raises(ValueError, match="noise suite draws its latent noise call by call"):
        run_eval(cfg)
    assert not tmp_path.joinpath("noise").exists()
