"""``scripts/gpu_check.sh`` runs on a CPU with tiny sizes (``--device=cpu --size=tiny``), so the script a GPU machine
runs cannot rot: every step (latency, training rate with and without the cache and the --cache_views it suggests,
lcla-record / augment / train / eval, over an earlier check's directory) and both reports."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_gpu_check_runs_on_cpu_with_tiny_sizes(tmp_path):
    out = tmp_path / "gpu_check"
    stale = out / "run" / "eval" / "main"  # an earlier check's short run: replaced, not refused by lcla-eval
    stale.mkdir(parents=True)
    (stale / "results.json").write_text("{}")
    env = {**os.environ, "PYTHON": sys.executable, "PYTHONPATH": str(REPO), "LCLA_LOG_LEVEL": "WARNING"}
    result = subprocess.run(
        [
            "bash",
            str(REPO / "scripts" / "gpu_check.sh"),
            "--device=cpu",
            "--size=tiny",
            f"--output_dir={out}",
            "--record_frames=60",
            "--batch_sizes=[1,4]",
            "--train_frames=4",
            "--train_steps=1",
            "--repeats=1",
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=1500,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    report = json.loads((out / "gpu_check.json").read_text())
    names = [m["measure"] for m in report["measures"]]
    assert "CUDA available" in names and "bf16 supported" in names
    for batch in (1, 4):
        for stage in ("backbone", "adapter", "head"):
            assert f"{stage} ms per step, batch {batch}, fp32" in names
    step = next(m for m in report["measures"] if m["measure"].startswith("LCLAA step ms, batch 1, fp32"))
    assert step["baseline"] == pytest.approx(74.24) and step["ratio"] == pytest.approx(step["value"] / 74.24)
    rates = [m for m in report["measures"] if m["measure"].startswith("training samples/s")]
    assert len(rates) == 2 and all(m["value"] > 0 for m in rates)
    choice = next(m for m in report["measures"] if m["measure"].startswith("lcla-train --cache_views"))
    assert choice["value"] == ("on_the_fly" if rates[1]["value"] >= rates[0]["value"] else "auto")
    assert [c["command"].split()[0] for c in report["commands"]] == [
        "lcla-record",
        "lcla-augment",
        "lcla-train",
        "lcla-eval",
    ]
    assert all(c["exit_code"] == 0 for c in report["commands"])
    table = (out / "gpu_check.md").read_text()
    assert "| measure | value | baseline | ratio | target | verdict |" in table and "| 74.24 |" in table
