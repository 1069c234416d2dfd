"""Stock LeRobot policies trained on an lcla recording with ``lerobot-train`` itself (the baselines' rows).

``stock_train_args`` builds the ``lerobot-train`` command line: offline on CPU (``pretrained_backbone_weights``
null: ACT's and diffusion's ImageNet ResNet weights are a download), inputs restricted to the ego camera and
``observation.state`` (without the list a stock policy takes every camera, the four ``ego_aug*`` views as four
extra cameras, and the privileged ``observation.environment_state`` too). ``train_stock`` runs it.

    lerobot-train --dataset.repo_id=lcla/demo_room_a_expert --dataset.root=outputs/demo/room_a_expert \\
      --policy.type=act --policy.pretrained_backbone_weights=null --policy.device=cpu --policy.push_to_hub=false \\
      --policy.input_features='{"observation.images.ego": {"type": "VISUAL", "shape": [3, 128, 128]},
                                "observation.state": {"type": "STATE", "shape": [4]}}' \\
      --policy.chunk_size=30 --policy.n_action_steps=10 --steps=300 --batch_size=8 --num_workers=0 \\
      --wandb.enable=false --output_dir=outputs/demo/train/act
"""

from __future__ import annotations

import json
import logging
import os
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Literal

from lcla_data import schema

logger = logging.getLogger(__name__)

StockType = Literal["act", "diffusion"]
# ACT's action chunk: 30 steps (1 s at 30 Hz) predicted, the first 10 executed before re-planning (its default
# chunk of 100 steps would drive 3.3 s open loop, too long for obstacle avoidance).
ACT_FLAGS = ("--policy.chunk_size=30", "--policy.n_action_steps=10")
# Diffusion: 2 observation frames, a 16-step horizon (divisible by its U-Net's downsampling), 8 executed.
DIFFUSION_FLAGS = (
    "--policy.n_obs_steps=2",
    "--policy.horizon=16",
    "--policy.n_action_steps=8",
    "--policy.crop_shape=null",
)
POLICY_FLAGS = {"act": ACT_FLAGS, "diffusion": DIFFUSION_FLAGS}


def stock_input_features(root: Path) -> dict[str, dict]:
    """The ego camera (its recorded size) and ``observation.state``, as ``--policy.input_features`` takes them."""
    info_file = Path(root) / "meta" / "info.json"
    features = json.loads(info_file.read_text())["features"]
    missing = [k for k in (schema.image_key(), schema.ROBOT_STATE) if k not in features]
    if missing:
        raise ValueError(
            f"{info_file}: features {missing} missing; expected an lcla recording with "
            f"{schema.image_key()} and {schema.ROBOT_STATE} (recorded since the observation.state change)"
        )
    height, width, channels = features[schema.image_key()]["shape"]
    return {
        schema.image_key(): {"type": "VISUAL", "shape": [channels, height, width]},
        schema.ROBOT_STATE: {"type": "STATE", "shape": list(features[schema.ROBOT_STATE]["shape"])},
    }


def stock_train_args(
    root: Path,
    output_dir: Path,
    policy_type: StockType = "act",
    steps: int = 300,
    batch_size: int = 8,
    repo_id: str = "lcla/local",
    seed: int = 0,
    extra: tuple[str, ...] = (),
) -> list[str]:
    """``lerobot-train`` arguments (without the program) for ``policy_type`` on the recording at ``root``;
    ``extra`` flags come last (a flag given twice: the last one wins)."""
    if policy_type not in POLICY_FLAGS:
        raise ValueError(f"policy_type: expected one of {list(POLICY_FLAGS)}, found {policy_type!r}")
    return [
        f"--dataset.repo_id={repo_id}",
        f"--dataset.root={root}",
        f"--policy.type={policy_type}",
        "--policy.pretrained_backbone_weights=null",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        f"--policy.input_features={json.dumps(stock_input_features(root))}",
        *POLICY_FLAGS[policy_type],
        f"--steps={steps}",
        f"--batch_size={batch_size}",
        "--num_workers=0",
        f"--save_freq={steps}",
        f"--log_freq={max(1, min(50, steps))}",
        f"--seed={seed}",
        "--wandb.enable=false",
        f"--output_dir={output_dir}",
        *extra,
    ]


def train_stock(
    root: Path,
    output_dir: Path,
    policy_type: StockType = "act",
    steps: int = 300,
    batch_size: int = 8,
    repo_id: str = "lcla/local",
    seed: int = 0,
    extra: tuple[str, ...] = (),
) -> Path:
    """Run ``lerobot-train`` (a subprocess: the CLI as a user runs it, its output shown); returns the
    ``pretrained_model`` dir."""
    program = Path(sys.executable).with_name("lerobot-train")
    command = [str(program), *stock_train_args(root, output_dir, policy_type, steps, batch_size, repo_id, seed, extra)]
    logger.info("training stock %s: %s", policy_type, shlex.join(command))
    # One torch thread unless told otherwise: two threads on 2 busy cores trained ACT 6x slower than one.
    env = {"OMP_NUM_THREADS": "1", **os.environ, "HF_HUB_OFFLINE": "1"}
    # lerobot-train's own logs and progress bar go to this process's stdout / stderr (a run takes minutes).
    run = subprocess.run(command, env=env)
    if run.returncode != 0:
        raise RuntimeError(
            f"lerobot-train --policy.type={policy_type} failed (exit {run.returncode}); its log is above"
        )
    model = Path(output_dir) / "checkpoints" / "last" / "pretrained_model"
    if not (model / "model.safetensors").is_file():
        raise RuntimeError(f"{model}: lerobot-train wrote no model.safetensors")
    return model
