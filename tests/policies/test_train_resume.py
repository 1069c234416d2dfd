"""``lcla-train`` killed mid-epoch (SIGKILL) and resumed ends with the weights and logs of an uninterrupted run."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time

import pytest
from policy_helpers import tiny_policy_flags


def _args(backbone_dir, dataset, out, *extra):
    return ["--policy.type=lclaa", f"--policy.backbone={backbone_dir}", *tiny_policy_flags("lclaa"),
            f"--dataset.root={dataset}", f"--output_dir={out}", "--batch_size=16", "--num_workers=0", "--log_every=1",
            "--progress=false", "--cache=false", "--policy.optimizer_lr=1e-3", "--epochs=3", "--save_every=2", *extra]


def _train(argv, **popen):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}  # both runs: the same kernels
    return subprocess.Popen([sys.executable, "-m", "models.train", *map(str, argv)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, **popen)


def _weights(out):
    from safetensors.torch import load_file

    return load_file(out / "checkpoints" / "last" / "pretrained_model" / "model.safetensors")


def _rows(path):
    return list(csv.DictReader(path.open()))


@pytest.mark.slow
def test_a_run_killed_mid_epoch_resumes_to_the_uninterrupted_result(backbone_dir, policy_dataset, tmp_path):
    import torch

    whole, killed = tmp_path / "whole", tmp_path / "killed"
    assert _train(_args(backbone_dir, policy_dataset, whole)).wait(timeout=600) == 0

    proc = _train(_args(backbone_dir, policy_dataset, killed))
    deadline = time.monotonic() + 600
    while not (killed / "checkpoints" / "000002").is_dir():  # a step checkpoint, before the first epoch ends
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read().decode()[-2000:]
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    total = int(_rows(whole / "train_log.csv")[-1]["step"])
    stopped = int((killed / "checkpoints" / "last").resolve().name)
    assert 2 <= stopped < total  # it was interrupted before the end

    resumed = _train(_args(backbone_dir, policy_dataset, killed, "--resume=true"))
    assert resumed.wait(timeout=600) == 0, resumed.stderr.read().decode()[-2000:]
    a, b = _weights(whole), _weights(killed)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    # The logs hold each step once, as the uninterrupted run's do (the rows after the checkpoint were cut back).
    assert [r["step"] for r in _rows(killed / "train_log.csv")] == [r["step"] for r in _rows(whole / "train_log.csv")]
    assert _rows(killed / "train_log.csv") == _rows(whole / "train_log.csv")
    assert _rows(killed / "val_log.csv") == _rows(whole / "val_log.csv")
