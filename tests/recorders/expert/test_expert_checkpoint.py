"""Expert checkpoints: safetensors + JSON, bit-identical round trips, clear errors on mismatches."""

import json
import re
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from recorders.expert import (
    CONFIG_NAME,
    DEFAULT_CHECKPOINT,
    WEIGHTS_NAME,
    ExpertCheckpointError,
    FrozenExpert,
    checkpoint_dir,
    load_expert,
    save_expert,
    shipped_names,
)


@pytest.fixture
def saved(tmp_path):
    expert = FrozenExpert.random(seed=3)
    save_expert(expert, tmp_path / "ckpt", {"env_config": {"room": "room_a"}, "training": {"command": "x"}})
    return expert, tmp_path / "ckpt"


def states(n=64):
    return np.random.default_rng(0).normal(size=(n, 159)).astype(np.float32)


def test_checkpoint_is_one_safetensors_and_one_json_file(saved):
    _, path = saved
    assert sorted(p.name for p in path.iterdir()) == sorted([WEIGHTS_NAME, CONFIG_NAME])
    tensors = load_file(str(path / WEIGHTS_NAME))
    assert "obs_scale" in tensors and tensors["hidden.0.0.weight"].shape == (512, 159)


def test_config_records_layout_taps_scale_and_provenance(saved):
    _, path = saved
    config = json.loads((path / CONFIG_NAME).read_text())
    assert config["architecture"] == {
        "obs_dim": 159,
        "action_dim": 2,
        "hidden_dims": [512, 256, 128],
        "activation": "elu",
    }
    assert config["latent_taps"] == [512, 256, 128] and config["default_latent_tap"] == 256
    assert len(config["obs_layout"]) == 159 and config["obs_layout"][:2] == ["goal_x", "goal_y"]
    assert config["action_scale"] == 40.0
    assert config["env_config"] == {"room": "room_a"} and config["training"] == {"command": "x"}


def test_round_trip_is_bit_identical_for_every_tap(saved):
    expert, path = saved
    loaded = load_expert(path)
    s = states()
    np.testing.assert_array_equal(loaded.act(s), expert.act(s))
    for tap, z in expert.encode_all(s).items():
        np.testing.assert_array_equal(loaded.encode(s, tap), z)
    for name, tensor in expert.actor.state_dict().items():
        assert torch.equal(loaded.actor.state_dict()[name], tensor), name


def test_two_loads_are_bit_identical_and_frozen(saved):
    _, path = saved
    a, b = load_expert(path), load_expert(path)
    np.testing.assert_array_equal(a.encode(states(), 256), b.encode(states(), 256))
    assert not any(p.requires_grad for p in a.actor.parameters()) and not a.actor.training


def test_a_checkpoint_with_another_obs_dim_is_refused_naming_file_and_field(tmp_path):
    save_expert(FrozenExpert.random(seed=0, obs_dim=12), tmp_path)
    with pytest.raises(
        ExpertCheckpointError,
        match=rf"{tmp_path / CONFIG_NAME}: field 'architecture.obs_dim' "
        r"is 12, expected 159",
    ):
        load_expert(tmp_path)
    assert load_expert(tmp_path, obs_dim=12).obs_dim == 12


def test_a_checkpoint_with_another_action_dim_is_refused(tmp_path):
    save_expert(FrozenExpert.random(seed=0, action_dim=3), tmp_path)
    with pytest.raises(ExpertCheckpointError, match=r"field 'architecture.action_dim' is 3, expected 2"):
        load_expert(tmp_path)


def test_requesting_a_tap_the_checkpoint_lacks_is_refused(saved):
    _, path = saved
    assert load_expert(path, tap=128).latent_taps == (512, 256, 128)
    with pytest.raises(ExpertCheckpointError, match=r"field 'latent_taps' is \[512, 256, 128\]; requested tap 64"):
        load_expert(path, tap=64)


def test_weights_that_disagree_with_the_config_are_refused(saved):
    _, path = saved
    tensors = load_file(str(path / WEIGHTS_NAME))
    tensors["head.weight"] = torch.zeros(3, 128)
    save_file(tensors, str(path / WEIGHTS_NAME))
    with pytest.raises(ExpertCheckpointError, match=rf"{path / WEIGHTS_NAME}: tensors do not match"):
        load_expert(path)


def test_a_config_missing_a_field_is_refused_naming_it(saved):
    _, path = saved
    config = json.loads((path / CONFIG_NAME).read_text())
    del config["latent_taps"]
    (path / CONFIG_NAME).write_text(json.dumps(config))
    with pytest.raises(ExpertCheckpointError, match=r"missing field 'latent_taps'"):
        load_expert(path)


def test_a_config_that_is_not_json_is_refused_in_one_line_naming_the_file(saved):
    _, path = saved
    (path / CONFIG_NAME).write_text('{"format_version": 1,')  # cut short
    file = re.escape(str(path / CONFIG_NAME))
    with pytest.raises(ExpertCheckpointError, match=rf"^{file}: not valid JSON \(.*\); expected the expert checkpoint"):
        load_expert(path)


def test_a_missing_directory_raises_file_not_found_naming_the_path(tmp_path):
    with pytest.raises(FileNotFoundError, match=str(tmp_path / "nope" / WEIGHTS_NAME)):
        load_expert(tmp_path / "nope")


def test_default_checkpoint_is_the_newest_shipped_expert_and_v1_stays_loadable_by_name_or_path(tmp_path, monkeypatch):
    shipped = DEFAULT_CHECKPOINT.parent
    numbered = [p for p in shipped.iterdir() if p.name[0] == "v" and p.name[1:].isdigit()]
    assert DEFAULT_CHECKPOINT == max(numbered, key=lambda p: int(p.name[1:]))  # issue 8: the newest is the default
    assert load_expert().config["source"] == str(DEFAULT_CHECKPOINT) == str(checkpoint_dir(None))
    v1 = load_expert(shipped / "room_a")  # by path, as before
    for name in ("room_a", "v1"):  # by name: expert v1 ships as checkpoints/room_a
        assert checkpoint_dir(name) == shipped / "room_a"
        assert load_expert(name).weights_hash() == v1.weights_hash()
    assert checkpoint_dir("v5") == shipped / "v5" and checkpoint_dir("outputs/x") == Path("outputs/x")
    monkeypatch.chdir(tmp_path)
    save_expert(FrozenExpert.random(seed=2), tmp_path / "v5")
    assert checkpoint_dir("v5") == Path("v5")  # a directory that exists here wins over the shipped name
    with pytest.raises(
        FileNotFoundError,
        match=r"v9/model.safetensors \(a directory, or a shipped expert's name: room_a, v1, v5\)",
    ):
        load_expert("v9")


def test_the_shipped_experts_are_v1_and_the_default_v5():
    # v2-v4 were steps towards v5 (docs/expert.md "Retired experts"); v1 stays for the appendix
    assert shipped_names() == ["room_a", "v1", "v5"]
    assert not (DEFAULT_CHECKPOINT.parent / "v4").exists()


def test_shipped_checkpoint_has_no_pickles():
    names = sorted(p.name for p in DEFAULT_CHECKPOINT.iterdir())
    assert names == ["README.md", CONFIG_NAME, WEIGHTS_NAME]
    for p in DEFAULT_CHECKPOINT.iterdir():
        assert not p.read_bytes().startswith(b"\x80"), f"{p} looks like a pickle"


def test_an_env_whose_observation_differs_from_the_checkpoints_is_refused_naming_the_field(tmp_path):
    from types import SimpleNamespace

    from recorders.expert.checkpoint import OBSERVATION_FIELDS, check_observation_env, observation_env_flags
    from recorders.expert.evaluate import EvalConfig, run_eval
    from recorders.rollout import load_expert_for
    from recorders.sim import V0_WORLD, EnvConfig

    trained = {"room": "room_a", "physics": "v1", "clip_obstacle_features": True, "obstacle_order": "nearest"}
    save_expert(FrozenExpert.random(seed=1), tmp_path / "v4", {"env_config": trained})
    save_expert(FrozenExpert.random(seed=1), tmp_path / "old", {"env_config": {"room": "room_a"}})  # v1-era fields
    expert = load_expert(tmp_path / "v4")
    match = EnvConfig(
        physics="v1", clip_obstacle_features=True, obstacle_order="nearest", path_hint="none", room="room_b"
    )
    check_observation_env(expert, match)  # room, start, ... may differ
    # Fields missing from env_config: the values before the fields existed (expert v1's world), not today's defaults.
    check_observation_env(load_expert(tmp_path / "old"), EnvConfig(**V0_WORLD))
    with pytest.raises(
        ExpertCheckpointError,
        match=r"old/config.json: field 'env_config.physics' is 'v0', the env has "
        r"'v1' \(and 3 more fields\); evaluate or record this expert with --env.physics v0 "
        r"--env.clip_obstacle_features false --env.obstacle_order xy --env.path_hint none$",
    ):
        check_observation_env(load_expert(tmp_path / "old"), EnvConfig())
    assert set(V0_WORLD) <= set(OBSERVATION_FIELDS) and all(OBSERVATION_FIELDS[k] == v for k, v in V0_WORLD.items())
    check_observation_env(FrozenExpert.random(seed=0), EnvConfig())  # no env_config: nothing to check
    with pytest.raises(ExpertCheckpointError, match=r"'env_config.obstacle_order' is 'nearest', the env has 'xy'"):
        check_observation_env(expert, EnvConfig(obstacle_order="xy"))
    with pytest.raises(ExpertCheckpointError, match=r"v4/config.json: field 'env_config.physics' is 'v1'.*v0"):
        run_eval(EvalConfig(checkpoint=tmp_path / "v4", env=EnvConfig(**V0_WORLD), episodes_per_goal=1, progress=False))
    with pytest.raises(ExpertCheckpointError, match=r"obstacle_max_distance' is 5.0, the env has 4.0"):
        load_expert_for(
            SimpleNamespace(
                random_expert_seed=None, expert=tmp_path / "v4", env=match.with_overrides(obstacle_max_distance=4.0)
            )
        )
    assert observation_env_flags(tmp_path / "v4") == (
        "--env.physics v1 --env.clip_obstacle_features true --env.obstacle_order nearest --env.path_hint none "
        "--env.num_obstacle_clusters 50 --env.obstacle_max_distance 5.0"
    )
    # a hinted expert also fixes the hinted path's shape; without the hint those fields are not compared
    hinted = {**trained, "path_hint": "pursuit", "path_clearance": 0.22, "path_lookahead": 0.45}
    save_expert(FrozenExpert.random(seed=1), tmp_path / "v5", {"env_config": hinted})
    check_observation_env(expert, match.with_overrides(path_clearance=0.1))
    with pytest.raises(ExpertCheckpointError, match=r"'env_config.path_hint' is 'pursuit', the env has 'none'"):
        check_observation_env(load_expert(tmp_path / "v5"), match)
    with pytest.raises(ExpertCheckpointError, match=r"'env_config.path_clearance' is 0.22, the env has 0.1"):
        check_observation_env(
            load_expert(tmp_path / "v5"), match.with_overrides(path_hint="pursuit", path_clearance=0.1)
        )
    flags = observation_env_flags(tmp_path / "v5")
    assert "--env.path_hint pursuit" in flags and flags.endswith("--env.path_clearance 0.22 --env.path_lookahead 0.45")
