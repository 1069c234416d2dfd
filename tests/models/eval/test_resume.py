"""``lcla-eval --resume=true``: a run killed mid-way (a real SIGKILL of ``python -m models.eval.evaluate``) and
resumed writes the episodes and metrics of an uninterrupted run; a finished run is returned as stored; the noise
suite plays an interrupted block again whole."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest
from eval_helpers import short_env

from lcla_data import schema

REPO = Path(__file__).resolve().parents[3]
TIMINGS = ("episodes_per_s", "inference_ms", "inference_rows_per_call")  # measured, so never equal between runs


def _flags(policies: list[str], steps: int = 12) -> list[str]:
    # One env: a policy call's rows (and so its float rounding) are the same however the run was cut.
    return [
        f"--policies=[{','.join(policies)}]",
        "--episodes_per_goal=2",
        "--goals=[green_sofa,black_tv]",
        "--rooms=[room_a]",
        "--num_envs=1",
        "--workers=1",
        "--progress=false",
        "--env.image_size=[64,64]",
        f"--env.episode_seconds={steps / schema.FPS}",
    ]


def _lines(path: Path) -> list[str]:
    return path.read_text().splitlines(keepends=True) if path.is_file() else []


def _metrics(results: dict) -> dict:
    """results.json without what is measured (timings) or says how the run went (resumed_episodes)."""
    rows = {
        p: {k: {f: v for f, v in row.items() if f not in TIMINGS} for k, row in rs.items()}
        for p, rs in results["protocols"].items()
    }
    return {**{k: v for k, v in results.items() if k not in ("protocols", "resumed_episodes")}, "protocols": rows}


@pytest.mark.slow
@pytest.mark.e2e
def test_a_killed_run_resumed_writes_the_episodes_of_an_uninterrupted_run(tmp_path, policy_checkpoints):
    from models.eval.evaluate import main

    flags = _flags(["expert", str(policy_checkpoints["lclaa"])])  # 4 expert episodes, then 4 of lclaa
    killed = tmp_path / "killed"
    env = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl", "HF_HUB_OFFLINE": "1"}
    run = subprocess.Popen(
        [sys.executable, "-m", "models.eval.evaluate", *flags, f"--output_dir={killed}"],
        cwd=REPO,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    episodes = killed / "main" / "episodes.jsonl"
    deadline = time.monotonic() + 600
    while len(_lines(episodes)) < 5 and run.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)  # kill it an episode into the second policy's block
    os.kill(run.pid, signal.SIGKILL)
    _, stderr = run.communicate(timeout=60)
    assert run.returncode == -signal.SIGKILL, stderr[-2000:]
    written = _lines(episodes)
    assert 5 <= len(written) < 8, stderr[-2000:]
    assert json.loads((killed / "main" / "results.json").read_text())["complete"] is False
    with episodes.open("a") as f:  # as if killed while writing a line: resume drops it, never reads it
        f.write('{"policy": "lclaa", "source": ')

    main([*flags, f"--output_dir={killed}", "--resume=true"])
    whole = tmp_path / "whole"
    main([*flags, f"--output_dir={whole}"])
    resumed, uninterrupted = (json.loads((d / "main" / "results.json").read_text()) for d in (killed, whole))
    assert episodes.read_text() == (whole / "main" / "episodes.jsonl").read_text()
    assert _lines(episodes)[: len(written)] == written  # the killed run's lines kept as they were
    assert resumed["complete"] is True and resumed["resumed_episodes"] == len(written)
    assert _metrics(resumed) == _metrics(uninterrupted)
    assert resumed["protocols"]["paper"]["lclaa"]["room_a"]["episodes"] == 4


def _files(directory: Path) -> dict[str, bytes]:
    return {str(p.relative_to(directory)): p.read_bytes() for p in sorted(directory.rglob("*")) if p.is_file()}


def test_resuming_a_finished_run_returns_its_results_and_writes_nothing(tmp_path):
    from models.eval.evaluate import LclaEvalConfig, run_eval

    cfg = LclaEvalConfig(
        policies=["expert"],
        episodes_per_goal=1,
        goals=["green_sofa"],
        rooms=["room_a"],
        env=short_env(6),
        output_dir=tmp_path,
        progress=False,
    )
    results = run_eval(cfg)
    assert results["complete"] is True and results["resumed_episodes"] == 0
    before = _files(tmp_path)
    assert run_eval(replace(cfg, resume=True)) == json.loads((tmp_path / "main" / "results.json").read_text())
    assert _files(tmp_path) == before


def test_the_noise_suite_plays_an_interrupted_block_again_whole(tmp_path):
    """Its noise comes from one generator per (room, protocol, sigma) block, drawn call by call, so the episodes
    left of a block cannot be played alone: the block's finished lines are cut and it is played again."""
    import shutil

    from models.eval.evaluate import LclaEvalConfig, run_eval

    cfg = LclaEvalConfig(
        suite="noise",
        noise_sigmas=[0.0, 2.0],
        episodes_per_goal=2,
        goals=["green_sofa", "black_tv"],
        rooms=["room_a"],
        num_envs=1,
        env=short_env(20),
        output_dir=tmp_path / "whole",
        progress=False,
    )
    whole = run_eval(cfg)
    shutil.copytree(tmp_path / "whole", tmp_path / "cut")
    episodes = tmp_path / "cut" / "noise" / "episodes.jsonl"
    lines = _lines(episodes)
    assert len(lines) == 8
    episodes.write_text("".join(lines[:6]))  # sigma 0 finished, 2 of sigma 2's 4 episodes
    results = tmp_path / "cut" / "noise" / "results.json"
    results.write_text(json.dumps({**json.loads(results.read_text()), "complete": False}))
    resumed = run_eval(replace(cfg, output_dir=tmp_path / "cut", resume=True))
    assert episodes.read_text() == "".join(lines)
    assert resumed["protocols"] == whole["protocols"] and resumed["resumed_episodes"] == 4


def test_a_run_stopped_before_its_first_episode_is_no_run_to_keep(tmp_path):
    """A run that failed after writing its settings but before its first episode (a policy that failed to load)
    leaves nothing to lose: the next run needs no --resume."""
    from models.eval.evaluate import LclaEvalConfig, run_eval

    (tmp_path / "main").mkdir()
    (tmp_path / "main" / "eval_config.json").write_text("{}")
    (tmp_path / "main" / "episodes.jsonl").write_text("")
    cfg = LclaEvalConfig(
        policies=["expert"],
        episodes_per_goal=1,
        goals=["green_sofa"],
        rooms=["room_a"],
        env=short_env(6),
        output_dir=tmp_path,
        progress=False,
    )
    assert run_eval(cfg)["complete"] is True
    assert len(_lines(tmp_path / "main" / "episodes.jsonl")) == 1


def test_a_resumed_run_may_change_fast_backbone_but_not_what_it_measures(tmp_path):
    """``--fast_backbone`` decides how the backbone computes (float rounding), not what is measured: a resumed run may
    change it, and may resume a run whose settings predate the field; any measured setting still has to match."""
    from models.eval.evaluate import LclaEvalConfig
    from models.eval.outputs import Outputs, config_record

    cfg = LclaEvalConfig(output_dir=tmp_path)
    directory = tmp_path / "main"
    directory.mkdir()
    stored = config_record(cfg)
    (directory / "episodes.jsonl").write_text("{}\n")
    for earlier in (stored, {k: v for k, v in stored.items() if k != "fast_backbone"}):
        (directory / "eval_config.json").write_text(json.dumps(earlier))
        assert Outputs(directory, config_record(replace(cfg, fast_backbone=False)), resume=True).resumed
    with pytest.raises(ValueError, match=r"eval_config.json: seed: the run to resume has 10000, this one 1"):
        Outputs(directory, config_record(replace(cfg, seed=1)), resume=True)
