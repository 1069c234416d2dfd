"""``lcla-demo``'s recording half (``models.demo.record_demo``) records, augments, browses and draws maps; a second
run replaces its own outputs."""

import json

import pytest

from lcla_data import schema
from lcla_data.integrity import pointer_problems
from models.demo import AUGMENTED, DATASET, RECORDING, record_demo
from recorders.sim import EnvConfig


@pytest.mark.slow
@pytest.mark.e2e
def test_demo_recording_runs_end_to_end_and_reruns_in_place(tmp_path):
    out = tmp_path / "demo"
    env = EnvConfig(start="random", image_size=(64, 64))
    first = record_demo(out, 40, env, progress=False)
    assert first["frames"] >= 40 and first["outcomes"]["success"] == first["episodes"]
    assert (out / RECORDING).stat().st_size > 0
    assert (out / "room_a_top_down.png").exists() and (out / "room_b_top_down.png").exists()
    info = json.loads((out / AUGMENTED / "meta" / "info.json").read_text())
    assert all(schema.augmented_key(v) in info["features"] for v in range(schema.NUM_AUGMENTED_VIEWS))
    assert schema.ROBOT_STATE in info["features"]
    assert pointer_problems(out / DATASET) == [] and pointer_problems(out / AUGMENTED) == []

    second = record_demo(out, 40, env, progress=False)  # the dataset roots exist: replaced instead of failing
    assert second["frames"] == first["frames"] and (out / DATASET / "meta" / "info.json").exists()
