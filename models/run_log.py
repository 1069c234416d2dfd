"""A training run's logs and checkpoints: one implementation for ``lcla-train`` and ``lcla-pretrain-backbone``.

``RunLog(run_dir, logs, resume_step)`` keeps a run's CSV logs (``append``: one row a call, the header from the
first row), its TensorBoard events (``tensorboard/``; none, with a warning, where tensorboard is not installed)
and its loss-curve PNG (``plot``). Resuming at ``resume_step`` first cuts each of ``logs`` back to its rows at or
before that step and purges the TensorBoard events after it: the resumed run writes those steps again, so its
logs hold each step once, as an uninterrupted run's do.

``write_checkpoint(directory)`` is how either command writes a checkpoint: into ``.tmp-<name>`` beside it, then
renamed into place (an existing one set aside as ``.old-<name>`` first and removed after), so a checkpoint
directory is complete or absent; a kill mid-write leaves only the temporary one, which the next write replaces.
What goes inside is the command's own layout: ``lcla-train`` writes LeRobot's ``checkpoints/<step>/``
(``pretrained_model/``, ``training_state/``), ``lcla-pretrain-backbone`` one ``checkpoint/``
(``model.safetensors``, ``optimizer.safetensors``, ``state.json``).
"""

from __future__ import annotations

import contextlib
import csv
import logging
import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

logger = logging.getLogger(__name__)

LOSS_CURVE = "loss_curve.png"


@dataclass(frozen=True)
class Curve:
    """One line of the loss-curve PNG: the CSV log ``log``'s ``column`` against its ``step`` (empty cells skipped)."""

    log: str  # CSV file name in the run directory
    column: str  # the plotted column
    label: str  # its legend entry
    style: str = "-"  # matplotlib format string


class RunLog:
    """CSV logs, TensorBoard events and the loss-curve PNG of the run in ``run_dir`` (created if missing)."""

    def __init__(self, run_dir: Path, logs: tuple[str, ...], resume_step: int = 0) -> None:
        self.dir = Path(run_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        for name in logs:
            self._cut(name, resume_step)
        self.tensorboard = None
        try:
            from torch.utils.tensorboard import SummaryWriter

            purge = resume_step + 1 if resume_step else None  # TensorBoard hides the events at and after it
            self.tensorboard = SummaryWriter(str(self.dir / "tensorboard"), purge_step=purge)
        except ImportError:
            logger.warning("tensorboard is not installed: no TensorBoard events (CSV logs and PNG still written)")

    def rows(self, name: str) -> list[dict[str, str]]:
        """The rows of the CSV log ``name`` (none when it does not exist yet)."""
        path = self.dir / name
        if not path.exists():
            return []
        with path.open(newline="") as f:
            return list(csv.DictReader(f))

    def _cut(self, name: str, step: int) -> None:
        """Drop the rows of ``name`` after ``step``; a log left without rows is removed (the next row writes the
        header again)."""
        rows = self.rows(name)
        kept = [r for r in rows if int(r["step"]) <= step]
        if len(kept) == len(rows):
            return
        path = self.dir / name
        if not kept:
            path.unlink()
            return
        tmp = path.with_name(path.name + ".tmp")
        with tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(kept)
        tmp.replace(path)

    def append(self, name: str, row: dict[str, Any]) -> None:
        """Append ``row`` to the CSV log ``name`` (written to disk before this returns)."""
        path = self.dir / name
        new = not path.exists()
        with path.open("a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(row))
            if new:
                writer.writeheader()
            writer.writerow(row)

    def scalars(self, step: int, values: dict[str, float]) -> None:
        """TensorBoard points at ``step``, one per tag (``{"train/loss": 0.3, ...}``)."""
        if self.tensorboard is not None:
            for tag, value in values.items():
                self.tensorboard.add_scalar(tag, value, step)

    def flush(self) -> None:
        if self.tensorboard is not None:
            self.tensorboard.flush()

    def plot(self, curves: tuple[Curve, ...], ylabel: str = "loss", log_scale: bool = False) -> None:
        """Draw ``curves`` against the step into ``loss_curve.png``."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
        for curve in curves:
            points = [(int(r["step"]), float(r[curve.column])) for r in self.rows(curve.log) if r.get(curve.column)]
            if points:
                ax.plot(*zip(*points, strict=True), curve.style, label=curve.label)
        ax.set_xlabel("step")
        ax.set_ylabel(ylabel)
        if log_scale:
            ax.set_yscale("log")
        ax.legend()
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(self.dir / LOSS_CURVE)
        plt.close(fig)

    def close(self) -> None:
        if self.tensorboard is not None:
            self.tensorboard.close()


@contextlib.contextmanager
def write_checkpoint(directory: Path) -> Iterator[Path]:
    """A fresh ``.tmp-<name>`` beside ``directory`` to write the checkpoint into; when the block ends without an
    error it replaces ``directory`` by renames, so ``directory`` is never half-written."""
    tmp = directory.with_name(f".tmp-{directory.name}")
    if tmp.exists():  # left by a kill mid-write
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    yield tmp
    if directory.exists():
        old = directory.with_name(f".old-{directory.name}")
        if old.exists():
            shutil.rmtree(old)
        os.replace(directory, old)
        os.replace(tmp, directory)
        shutil.rmtree(old)
    else:
        os.replace(tmp, directory)
