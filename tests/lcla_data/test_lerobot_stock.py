"""Stock LeRobot tools on an augmented lcla recording: ``lerobot-train`` trains ACT offline from the ego
camera and ``observation.state`` (the augmented cameras dropped by config), and ``lerobot-dataset-viz``
shows ``observation.state``."""

from __future__ import annotations

import json

import numpy as np
import pytest
from stock_helpers import BIN, run_tool

from lcla_data import schema


@pytest.mark.slow
def test_lerobot_train_act_two_steps_on_ego_and_observation_state(tiny_act):
    model, log = tiny_act  # lerobot-train on the augmented recording, inputs listed (models.stock_train)
    ego, state = schema.image_key(), schema.ROBOT_STATE
    assert "step:2 " in log and "End of training" in log
    config = json.loads((model / "config.json").read_text())
    # Only these two inputs: without the list ACT would take every camera (the four ego_aug views as
    # four extra cameras) and the privileged observation.environment_state too.
    assert set(config["input_features"]) == {ego, state}
    assert config["input_features"][state]["shape"] == [len(schema.ROBOT_STATE_NAMES)]
    assert config["input_features"][ego]["shape"] == [3, 64, 64]
    assert config["pretrained_backbone_weights"] is None  # ImageNet weights would be a download
    assert config["dim_model"] == 64 and config["chunk_size"] == 10  # later flags override the defaults
    assert (model / "model.safetensors").stat().st_size > 0


@pytest.mark.slow
@pytest.mark.e2e
def test_lerobot_dataset_viz_shows_observation_state(augmented, tmp_path):
    import pyarrow.parquet as pq
    import rerun.experimental as rrx

    root = augmented
    run_tool(
        tmp_path,
        BIN / "lerobot-dataset-viz",
        "--repo-id",
        "local/tiny_aug",
        "--root",
        root,
        "--episode-index",
        "1",
        "--save",
        "1",
        "--output-dir",
        tmp_path / "viz",
        "--num-workers",
        "0",
    )
    (rrd,) = (tmp_path / "viz").glob("*.rrd")
    store = rrx.RrdReader(rrd).store()
    assert "/state" in set(store.schema().entity_paths())  # lerobot-dataset-viz logs observation.state as /state
    logged = {}
    for chunk in store.stream().to_chunks():
        if str(chunk.entity_path) == "/state":
            batch = chunk.to_record_batch()
            logged.update(
                zip(batch.column("frame_index").to_pylist(), batch.column("Scalars:scalars").to_pylist(), strict=True)
            )
    table = pq.read_table(
        sorted((root / "data").rglob("*.parquet")),
        columns=["episode_index", schema.ROBOT_STATE],
        filters=[("episode_index", "=", 1)],
    )
    recorded = np.stack(table.column(schema.ROBOT_STATE).to_numpy(zero_copy_only=False))
    assert sorted(logged) == list(range(len(recorded))) == list(range(20))
    np.testing.assert_allclose(np.array([logged[i] for i in range(20)]), recorded, rtol=1e-6)
