"""The benchmark report every ``tests/benchmarks`` test ends with.

    def test_env_throughput(bench):
        bench.row("env steps/s", step_rate, baseline=raw_rate, min_ratio=0.4, target=5000)
        bench.finish()  # prints the table, writes outputs/bench/<test>.json, fails on a missed ratio target

``bench`` (a fixture in ``conftest.py``) is a ``BenchReport`` named after the test. Each row is a
measure, its value, a baseline measured in the same run, their ratio and targets. Only ratio targets
(``min_ratio`` / ``max_ratio``) decide the verdict, because value and baseline see the same machine
noise; an absolute ``target`` is shown with ``(info)`` and never fails (these machines are shared).
Quote medians of several repeats as values.
"""

from __future__ import annotations

import json
import platform
import time
from dataclasses import asdict, dataclass
from pathlib import Path

BENCH_DIR = Path(__file__).resolve().parents[2] / "outputs" / "bench"
COLUMNS = ("measure", "value", "baseline", "ratio", "target", "verdict")


@dataclass
class BenchRow:
    measure: str
    value: float
    unit: str = ""
    baseline: float | None = None  # the same quantity for the reference, measured in the same run
    baseline_name: str = ""  # what the baseline is (e.g. "raw mj_step")
    min_ratio: float | None = None  # value / baseline must be >= this
    max_ratio: float | None = None  # value / baseline must be <= this (costs: time, size)
    target: str = ""  # an absolute target, informational only (e.g. ">= 150 frames/s")

    @property
    def ratio(self) -> float | None:
        return None if not self.baseline else self.value / self.baseline

    @property
    def ratio_target(self) -> str:
        parts = ([f">= {self.min_ratio:g}x"] if self.min_ratio is not None else []) + (
            [f"<= {self.max_ratio:g}x"] if self.max_ratio is not None else []
        )
        return " and ".join(parts)

    @property
    def passed(self) -> bool | None:
        """None when the row has no ratio target."""
        if self.min_ratio is None and self.max_ratio is None:
            return None
        if self.ratio is None:
            return False
        return (self.min_ratio is None or self.ratio >= self.min_ratio) and (
            self.max_ratio is None or self.ratio <= self.max_ratio
        )

    def cells(self) -> tuple[str, ...]:
        unit = f" {self.unit}" if self.unit else ""
        baseline = (
            ""
            if self.baseline is None
            else f"{_num(self.baseline)}{unit}" + (f" ({self.baseline_name})" if self.baseline_name else "")
        )
        targets = [t for t in (self.ratio_target, f"{self.target} (info)" if self.target else "") if t]
        verdict = {True: "pass", False: "FAIL", None: "-"}[self.passed]
        return (
            self.measure,
            f"{_num(self.value)}{unit}",
            baseline,
            "" if self.ratio is None else f"{self.ratio:.2f}x",
            "; ".join(targets),
            verdict,
        )


def _num(x: float) -> str:
    return f"{x:,.0f}" if abs(x) >= 100 else f"{x:.3g}"


class BenchReport:
    """Rows of one benchmark; ``finish`` prints them as a table, writes JSON and asserts the ratio targets."""

    def __init__(self, name: str, out_dir: Path = BENCH_DIR):
        self.name, self.out_dir = name, Path(out_dir)
        self.rows: list[BenchRow] = []
        self.notes: list[str] = []

    def row(self, measure: str, value: float, unit: str = "", **kwargs) -> BenchRow:
        """Add a row (``baseline``, ``baseline_name``, ``min_ratio``, ``max_ratio``, ``target``: see ``BenchRow``)."""
        row = BenchRow(measure, float(value), unit, **kwargs)
        self.rows.append(row)
        return row

    def note(self, text: str) -> None:
        """A line printed under the table and kept in the JSON (context: sizes, settings, paper numbers)."""
        self.notes.append(text)

    def table(self) -> str:
        cells = [COLUMNS, *(r.cells() for r in self.rows)]
        widths = [max(len(c[i]) for c in cells) for i in range(len(COLUMNS))]
        lines = [" | ".join(c[i].ljust(widths[i]) for i in range(len(COLUMNS))).rstrip() for c in cells]
        lines.insert(1, "-|-".join("-" * w for w in widths))
        return "\n".join([f"[bench] {self.name}", *lines, *(f"  {n}" for n in self.notes)])

    def write(self) -> Path:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        path = self.out_dir / f"{self.name}.json"
        payload = {
            "name": self.name,
            "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "machine": platform.node(),
            "rows": [{**asdict(r), "ratio": r.ratio, "verdict": r.cells()[-1]} for r in self.rows],
            "notes": self.notes,
        }
        path.write_text(json.dumps(payload, indent=1) + "\n")
        return path

    def finish(self) -> Path:
        """Print the table, write ``outputs/bench/<name>.json`` and fail if a ratio target was missed."""
        print("\n" + self.table())
        path = self.write()
        print(f"  -> {path}")
        failed = [r.measure for r in self.rows if r.passed is False]
        assert not failed, f"{self.name}: ratio target missed for {failed} (see {path})"
        return path
