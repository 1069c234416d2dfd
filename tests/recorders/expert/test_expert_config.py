"""``lcla-train-expert``'s nested settings: ``--warm_start.*``, ``--dagger.*``, ``--ppo.*`` parse into their
sub-configs, a flag of the flat form before the nesting names its new name, and the flat ``training.config`` the
shipped experts store reads into the nested form."""

from __future__ import annotations

import json
from dataclasses import fields
from pathlib import Path

import pytest

from lcla_data.cli import parse_config
from recorders.expert.hyperparameters import flat_field_names, nested_training_config, renamed_flags
from recorders.expert.train import TrainConfig, main
from recorders.expert.train_config import config_dict

CHECKPOINTS = Path(__file__).resolve().parents[3] / "recorders" / "expert" / "checkpoints"


def test_nested_flags_set_their_sub_config_and_leave_the_rest_at_the_defaults():
    cfg = parse_config(
        "train-expert",
        TrainConfig,
        [
            "--warm_start.method",
            "dagger",
            "--dagger.iterations",
            "3",
            "--ppo.gamma",
            "0.98",
            "--ppo.critic_dims",
            "[64,64]",
        ],
    )
    assert (cfg.warm_start.method, cfg.dagger.iterations, cfg.ppo.gamma) == ("dagger", 3, 0.98)
    assert tuple(cfg.ppo.critic_dims) == (64, 64)
    default = TrainConfig()
    assert cfg.warm_start.epochs == default.warm_start.epochs and cfg.dagger.beta == default.dagger.beta
    assert cfg.ppo.learning_rate == default.ppo.learning_rate and cfg.env.start == "random"


def test_a_flag_of_the_flat_form_ends_in_one_line_naming_its_new_name(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--warm_start", "dagger", "--warm_start_epochs=3", "--gamma", "0.9"])
    assert exit_info.value.code == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith(
        "lcla-train-expert: error: --warm_start dagger is now --warm_start.method dagger, "
        "--warm_start_epochs is now --warm_start.epochs, --gamma is now --ppo.gamma"
    )


def test_nested_flags_are_not_taken_for_renamed_ones():
    assert renamed_flags(["--warm_start.method", "dagger", "--dagger.beta=0.5", "--seed", "1"]) is None


def test_every_flat_name_maps_to_a_field_of_its_sub_config():
    for flat, (group, name) in flat_field_names().items():
        assert name in {f.name for f in fields(type(getattr(TrainConfig(), group)))}, flat


def test_a_nested_config_reads_as_it_is():
    stored = config_dict(TrainConfig())
    assert nested_training_config(stored) == stored


@pytest.mark.parametrize("name", sorted(p.name for p in CHECKPOINTS.iterdir() if (p / "config.json").is_file()))
def test_a_shipped_experts_flat_training_config_reads_into_the_nested_form(name):
    stored = json.loads((CHECKPOINTS / name / "config.json").read_text())["training"]["config"]
    nested = nested_training_config(stored)
    flat = flat_field_names()
    assert not set(nested) & set(flat) - {"warm_start"} and not isinstance(nested.get("warm_start", {}), str)
    for key, value in stored.items():
        if key in flat:
            group, field_name = flat[key]
            assert nested[group][field_name] == value, key
    if "env" in stored:  # v2 on: every field is one of TrainConfig's (v1 predates the nested env)
        top = {f.name for f in fields(TrainConfig)}
        assert set(nested) <= top
        for group in ("warm_start", "dagger", "ppo"):
            assert set(nested.get(group, {})) <= {f.name for f in fields(type(getattr(TrainConfig(), group)))}
