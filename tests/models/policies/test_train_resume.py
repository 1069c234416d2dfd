"""``lcla-train`` killed (SIGKILL) mid-epoch, or while it writes a checkpoint, and resumed ends with the weights and
logs of an uninterrupted run; a checkpoint directory is complete or absent."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time

import pytest
from policy_helpers import train_args

from models.train import newest_checkpoint


def _args(backbone_dir, dataset, out, *extra):
    return train_args("lclaa", backbone_dir, dataset, out, "--epochs=3", "--save_every=2", *extra)


def _train(argv, **popen):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}  # both runs: the same kernels
    return subprocess.Popen(
        [sys.executable, "-m", "models.train", *map(str, argv)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        **popen,
    )


def _weights(out):
    from safetensors.torch import load_file

    return load_file(out / "checkpoints" / "last" / "pretrained_model" / "model.safetensors")


def _rows(path):
    return list(csv.DictReader(path.open()))


@pytest.fixture(scope="module")
def whole(backbone_dir, policy_dataset, tmp_path_factory):
    """The uninterrupted run both kills are compared with."""
    out = tmp_path_factory.mktemp("resume") / "whole"
    assert _train(_args(backbone_dir, policy_dataset, out)).wait(timeout=600) == 0
    return out


def _kill_when(proc, ready, deadline_s=600.0):
    deadline = time.monotonic() + deadline_s
    while not ready():
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read().decode()[-2000:]
        time.sleep(0.001)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)


def _resume_to_the_uninterrupted_result(backbone_dir, policy_dataset, killed, whole):
    import torch

    resumed = _train(_args(backbone_dir, policy_dataset, killed, "--resume=true"))
    assert resumed.wait(timeout=600) == 0, resumed.stderr.read().decode()[-2000:]
    a, b = _weights(whole), _weights(killed)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    # The logs hold each step once, as the uninterrupted run's do (the rows after the checkpoint were cut back).
    assert [r["step"] for r in _rows(killed / "train_log.csv")] == [r["step"] for r in _rows(whole / "train_log.csv")]
    assert _rows(killed / "train_log.csv") == _rows(whole / "train_log.csv")
    assert _rows(killed / "val_log.csv") == _rows(whole / "val_log.csv")


@pytest.mark.slow
def test_a_run_killed_mid_epoch_resumes_to_the_uninterrupted_result(backbone_dir, policy_dataset, whole, tmp_path):
    killed = tmp_path / "killed"
    proc = _train(_args(backbone_dir, policy_dataset, killed))
    _kill_when(proc, lambda: (killed / "checkpoints" / "000002").is_dir())  # a step checkpoint, mid-epoch
    total = int(_rows(whole / "train_log.csv")[-1]["step"])
    stopped = int(newest_checkpoint(killed).name)  # what a resume continues from (last may lag it by the kill)
    assert 2 <= stopped < total  # it was interrupted before the end
    _resume_to_the_uninterrupted_result(backbone_dir, policy_dataset, killed, whole)


@pytest.mark.slow
def test_a_run_killed_while_writing_a_checkpoint_keeps_only_complete_ones(
    backbone_dir, policy_dataset, whole, tmp_path
):
    killed = tmp_path / "killed"
    proc = _train(_args(backbone_dir, policy_dataset, killed))
    checkpoints = killed / "checkpoints"
    _kill_when(
        proc,
        lambda: (
            checkpoints.is_dir()
            and any(p.name.startswith(".tmp-") and p.name != ".tmp-000002" for p in checkpoints.iterdir())
        ),
    )
    half = [int(p.name.removeprefix(".tmp-")) for p in checkpoints.iterdir() if p.name.startswith(".tmp-")]
    assert half  # killed with a checkpoint half-written
    complete = sorted(int(d.name) for d in checkpoints.glob("[0-9]*"))
    for step in complete:  # every named checkpoint is whole
        directory = checkpoints / f"{step:06d}"
        assert (directory / "pretrained_model" / "model.safetensors").is_file()
        assert (directory / "pretrained_model" / "policy_postprocessor.json").is_file()
        assert (directory / "training_state" / "training_step.json").is_file()
    assert int(newest_checkpoint(killed).name) == complete[-1] < max(half)  # the last complete one
    _resume_to_the_uninterrupted_result(backbone_dir, policy_dataset, killed, whole)


def test_a_resume_continues_from_the_highest_numbered_checkpoint(tmp_path):
    assert newest_checkpoint(tmp_path) is None
    for name in ("000002", "000010", "000004", ".tmp-000012"):  # a half-written one is never a candidate
        (tmp_path / "checkpoints" / name).mkdir(parents=True)
    (tmp_path / "checkpoints" / "last").symlink_to("000004")  # a kill fell between 000010's rename and the link
    assert newest_checkpoint(tmp_path) == tmp_path / "checkpoints" / "000010"
