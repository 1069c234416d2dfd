"""``models.run_log``, the logs and checkpoints of lcla-train and lcla-pretrain-backbone: a resume cuts the logs back
to the checkpoint's step, and a checkpoint directory is complete or absent."""

from __future__ import annotations

import pytest

from models.run_log import Curve, RunLog, write_checkpoint


def _log(run_dir, steps, name="train_log.csv"):
    log = RunLog(run_dir, (name,))
    for step in steps:
        log.append(name, {"step": step, "loss": 1.0 / step, "val_loss": "" if step % 20 else 0.5})
    log.close()


def test_appended_rows_read_back_with_the_header_of_the_first(tmp_path):
    _log(tmp_path, [10, 20])
    rows = RunLog(tmp_path, ()).rows("train_log.csv")
    assert [r["step"] for r in rows] == ["10", "20"] and list(rows[0]) == ["step", "loss", "val_loss"]


def test_a_resume_cuts_every_log_back_to_the_checkpoints_step(tmp_path):
    _log(tmp_path, [10, 20, 30], "train_log.csv")
    _log(tmp_path, [20, 40], "val_log.csv")
    log = RunLog(tmp_path, ("train_log.csv", "val_log.csv"), resume_step=20)
    assert [r["step"] for r in log.rows("train_log.csv")] == ["10", "20"]
    assert [r["step"] for r in log.rows("val_log.csv")] == ["20"]
    log.append("train_log.csv", {"step": 30, "loss": 0.1, "val_loss": ""})  # the resumed run writes 30 again
    assert [r["step"] for r in log.rows("train_log.csv")] == ["10", "20", "30"]
    log.close()


def test_a_fresh_start_over_an_old_log_starts_it_again(tmp_path):
    _log(tmp_path, [10, 20])
    log = RunLog(tmp_path, ("train_log.csv",), resume_step=0)
    assert log.rows("train_log.csv") == []
    log.append("train_log.csv", {"step": 10, "loss": 0.3})
    assert log.rows("train_log.csv") == [{"step": "10", "loss": "0.3"}]  # its own header, not the old one
    log.close()


def test_the_loss_curve_skips_empty_cells(tmp_path):
    _log(tmp_path, [10, 20, 30, 40])
    log = RunLog(tmp_path, ())
    log.plot((Curve("train_log.csv", "loss", "train"), Curve("train_log.csv", "val_loss", "validation", "o-")))
    log.close()
    assert (tmp_path / "loss_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_checkpoint_replaces_the_previous_one_only_when_complete(tmp_path):
    directory = tmp_path / "checkpoint"
    with write_checkpoint(directory) as tmp:
        (tmp / "state.json").write_text("1")
    with pytest.raises(RuntimeError), write_checkpoint(directory) as tmp:  # killed mid-write
        (tmp / "state.json").write_text("2")
        raise RuntimeError
    assert (directory / "state.json").read_text() == "1"  # the previous checkpoint, whole
    with write_checkpoint(directory) as tmp:  # the next write starts the temporary directory afresh
        assert not any(tmp.iterdir())
        (tmp / "state.json").write_text("3")
    assert (directory / "state.json").read_text() == "3"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint"]
