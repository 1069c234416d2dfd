"""Running lerobot's own console scripts in tests (offline, from a temporary directory), and the tiny ACT that
``lerobot-train`` trains for two steps on the session's augmented recording (``tests/conftest.py: tiny_act``)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

BIN = Path(sys.executable).parent
# Widths small enough for 2 busy CPU cores; chunk 10 fits the 20-step episodes of the tiny recordings.
TINY_ACT_FLAGS = (
    "--policy.chunk_size=10",
    "--policy.n_action_steps=10",
    "--policy.dim_model=64",
    "--policy.dim_feedforward=128",
    "--policy.n_encoder_layers=1",
)


def run_tool(tmp: Path, *cmd: str | Path, env: dict[str, str] | None = None) -> str:
    """Run ``cmd`` in ``tmp`` offline (lerobot's home under ``tmp``); its stdout + stderr, asserting exit 0."""
    environment = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_LEROBOT_HOME": str(tmp / "hf_home"), **(env or {})}
    out = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=600, env=environment, cwd=tmp)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout + out.stderr


def train_tiny_act(root: Path, tmp: Path, steps: int = 2) -> tuple[Path, str]:
    """``lerobot-train --policy.type=act`` for ``steps`` steps on ``root``: (its ``pretrained_model``, its log)."""
    from models.stock_train import stock_train_args

    args = stock_train_args(
        root,
        tmp / "train",
        "act",
        steps=steps,
        batch_size=2,
        repo_id=f"local/{root.name}",
        extra=TINY_ACT_FLAGS + ("--log_freq=1",),
    )
    log = run_tool(tmp, BIN / "lerobot-train", *args)
    return tmp / "train" / "checkpoints" / "last" / "pretrained_model", log
