"""The benchmark report (``tests/benchmarks/reporting.py``): the table, the JSON, and a missed ratio
target that fails while an absolute target only informs."""

import importlib.util
import json
import sys
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location("reporting", Path(__file__).parent / "benchmarks" / "reporting.py")
reporting = sys.modules.setdefault("reporting", importlib.util.module_from_spec(_spec))
_spec.loader.exec_module(reporting)


def test_report_prints_the_table_and_writes_json(tmp_path, capsys):
    report = reporting.BenchReport("probe", out_dir=tmp_path)
    report.row("frames/s", 300.0, "frames/s", baseline=400.0, baseline_name="raw", min_ratio=0.5, target=">= 500")
    report.row("size", 2.0, "MB")
    path = report.finish()
    out = capsys.readouterr().out
    assert "measure | value | baseline | ratio | target | verdict" in " ".join(out.split())
    assert "0.75x" in out and "pass" in out and ">= 500 (info)" in out
    rows = json.loads(path.read_text())["rows"]
    assert path == tmp_path / "probe.json" and [r["verdict"] for r in rows] == ["pass", "-"]
    assert rows[0]["ratio"] == pytest.approx(0.75)


def test_a_missed_ratio_target_fails_the_benchmark(tmp_path):
    report = reporting.BenchReport("slow", out_dir=tmp_path)
    report.row("env steps/s", 100.0, baseline=1000.0, min_ratio=0.5)
    report.row("browse seconds", 9.0, baseline=3.0, max_ratio=2.0)
    with pytest.raises(AssertionError, match=r"ratio target missed for \['env steps/s', 'browse seconds'\]"):
        report.finish()
    assert json.loads((tmp_path / "slow.json").read_text())["rows"][0]["verdict"] == "FAIL"
