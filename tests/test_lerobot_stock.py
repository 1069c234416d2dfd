"""Stock LeRobot tools on an augmented lcla recording: ``lerobot-train`` trains ACT offline from the ego
camera and ``observation.state`` (the augmented cameras dropped by config), and ``lerobot-dataset-viz``
shows ``observation.state``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lcla_data import schema

BIN = Path(sys.executable).parent
ENV = {**os.environ, "HF_HUB_OFFLINE": "1"}


def _run(tmp: Path, *cmd: str) -> str:
    out = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=600,
                         env={**ENV, "HF_LEROBOT_HOME": str(tmp / "hf_home")}, cwd=tmp)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout + out.stderr


@pytest.mark.slow
def test_lerobot_train_act_two_steps_on_ego_and_observation_state(augmented, tmp_path):
    root = augmented
    ego, state = schema.image_key(), schema.ROBOT_STATE
    # Only these two inputs: without the list ACT would take every camera (the four ego_aug views as
    # four extra cameras) and the privileged observation.environment_state too.
    inputs = {ego: {"type": "VISUAL", "shape": [3, 64, 64]}, state: {"type": "STATE", "shape": [4]}}
    log = _run(tmp_path, BIN / "lerobot-train", "--dataset.repo_id=local/tiny_aug", f"--dataset.root={root}",
               "--policy.type=act", "--policy.pretrained_backbone_weights=null",  # ImageNet weights: a download
               "--policy.device=cpu", "--policy.push_to_hub=false", f"--policy.input_features={json.dumps(inputs)}",
               "--policy.chunk_size=10", "--policy.n_action_steps=10", "--policy.dim_model=64",
               "--policy.dim_feedforward=128", "--policy.n_encoder_layers=1",
               "--steps=2", "--batch_size=2", "--num_workers=0", "--log_freq=1", "--save_freq=2",
               "--wandb.enable=false", f"--output_dir={tmp_path / 'train'}")
    assert "step:2 " in log and "End of training" in log
    model = tmp_path / "train" / "checkpoints" / "last" / "pretrained_model"
    config = json.loads((model / "config.json").read_text())
    assert set(config["input_features"]) == {ego, state}
    assert config["input_features"][state]["shape"] == [len(schema.ROBOT_STATE_NAMES)]
    assert (model / "model.safetensors").stat().st_size > 0


def test_lerobot_dataset_viz_shows_observation_state(augmented, tmp_path):
    import pyarrow.parquet as pq
    import rerun.experimental as rrx

    root = augmented
    _run(tmp_path, BIN / "lerobot-dataset-viz", "--repo-id", "local/tiny_aug", "--root", root, "--episode-index",
         "1", "--save", "1", "--output-dir", tmp_path / "viz", "--num-workers", "0")
    (rrd,) = (tmp_path / "viz").glob("*.rrd")
    store = rrx.RrdReader(rrd).store()
    assert "/state" in set(store.schema().entity_paths())  # lerobot-dataset-viz logs observation.state as /state
    logged = {}
    for chunk in store.stream().to_chunks():
        if str(chunk.entity_path) == "/state":
            batch = chunk.to_record_batch()
            logged.update(zip(batch.column("frame_index").to_pylist(), batch.column("Scalars:scalars").to_pylist(),
                              strict=True))
    table = pq.read_table(sorted((root / "data").rglob("*.parquet")), columns=["episode_index", schema.ROBOT_STATE],
                          filters=[("episode_index", "=", 1)])
    recorded = np.stack(table.column(schema.ROBOT_STATE).to_numpy(zero_copy_only=False))
    assert sorted(logged) == list(range(len(recorded))) == list(range(20))
    np.testing.assert_allclose(np.array([logged[i] for i in range(20)]), recorded, rtol=1e-6)
