"""DAgger on the geodesic planner (TrainConfig.warm_start.method = "dagger"): student rollouts labelled by the
planner."""

import json
import re

import numpy as np
import pytest

from recorders.expert import load_expert
from recorders.expert.dagger import build_labelling_envs, dagger_round, round_beta, validate_dagger
from recorders.expert.evaluate import evaluate_policy
from recorders.expert.hyperparameters import DaggerConfig, WarmStartConfig
from recorders.expert.network import FrozenExpert
from recorders.expert.train import TrainConfig, export, train
from recorders.sim import EnvConfig

WORLD = dict(start="random", physics="v1", clip_obstacle_features=True, domain_randomization=False)


def tiny_config(out=None, warm_start=None, dagger=None, **kw) -> TrainConfig:
    """A DAgger run small enough for a test; ``warm_start`` / ``dagger``: fields of those sub-configs to change."""
    warm = dict(method="dagger", episodes_per_goal=1, episodes_per_goal_procedural=0, epochs=2, label_clip=0.5)
    rounds = dict(iterations=1, episodes_per_goal=0, episodes_procedural=3, beta=0.0, epochs=1)
    base = dict(
        env=EnvConfig(room="procedural:3", **WORLD),
        procedural_rooms=1,
        procedural_seed=7,
        warm_start=WarmStartConfig(**{**warm, **(warm_start or {})}),
        dagger=DaggerConfig(**{**rounds, **(dagger or {})}),
        total_timesteps=0,
        num_envs=2,
        base_room_envs=1,
        eval_rooms=("procedural:7",),
        eval_episodes_per_goal=1,
        progress_bar=False,
        seed=3,
    )
    if out is not None:
        base["output_dir"] = out
    base.update(kw)
    return TrainConfig(**base)


@pytest.mark.slow
def test_a_dagger_round_labels_the_states_the_student_visited_with_the_planners_action_there():
    cfg = tiny_config()
    built = build_labelling_envs(cfg)
    assert [room for room, _, _ in built] == ["procedural:3", "procedural:7"]
    planner = built[1][2]
    seen_obs, planner_then = [], []
    student_act = FrozenExpert.random(seed=0).act

    def student(obs):  # records what it saw and, independently, what the planner says from the same pose
        seen_obs.append(np.array(obs, np.float32))
        planner_then.append(planner.action())
        return student_act(obs)

    new = dagger_round(cfg, built, student, 1)
    assert new["beta"] == 0.0 and new["student_fraction"] == 1.0 and new["episodes"] == 3
    assert len(new["obs"]) == len(new["actions"]) == len(new["returns"]) == len(seen_obs) > 3
    np.testing.assert_array_equal(new["obs"], np.stack(seen_obs))  # every visited state, in order
    np.testing.assert_array_equal(new["actions"], np.clip(np.stack(planner_then), -0.5, 0.5))  # stateless planner
    assert np.abs(new["actions"]).max() <= 0.5
    for _, env, _ in built:
        env.close()


def test_beta_mixes_planner_steps_in_and_decays_per_round():
    cfg = tiny_config(dagger=dict(beta=0.5, beta_decay=0.5))
    assert [round_beta(cfg, i) for i in (1, 2, 3)] == [0.5, 0.25, 0.125]
    built = build_labelling_envs(cfg)
    calls = []
    new = dagger_round(cfg, built, lambda obs: calls.append(1) or np.zeros(2, np.float32), 1)
    assert 0.0 < new["student_fraction"] < 1.0 and len(calls) == round(new["student_fraction"] * len(new["obs"]))
    for _, env, _ in built:
        env.close()


@pytest.mark.slow
def test_dagger_training_aggregates_rounds_and_exports_the_selected_round(tmp_path):
    out = tmp_path / "run"
    chosen = train(tiny_config(out))
    log = json.loads((out / "dagger.json").read_text())
    r0, r1 = log["rounds"]
    assert r1["samples"] == r0["samples"] + r1["new_samples"] and r1["new_samples"] > 0
    assert r1["student_fraction"] == 1.0 and r1["beta"] == 0.0
    for i in (0, 1):
        expert = load_expert(out / f"expert_dagger_{i}")
        assert expert.act(np.zeros(159, np.float32)).shape == (2,)
    config = json.loads((chosen / "config.json").read_text())
    assert config["training"]["algorithm"] == "DAgger on the geodesic planner"
    assert config["training"]["config"]["warm_start"]["method"] == "dagger"
    selected = load_expert(out / f"expert_dagger_{log['chosen_round']}")
    state = np.random.default_rng(0).normal(size=(8, 159)).astype(np.float32)
    np.testing.assert_array_equal(load_expert(chosen).act(state), selected.act(state))
    # the export evaluates in the world the expert was trained in (physics v1, clipped), from the fixed start
    cfg = tiny_config(out, final_eval_rooms=("procedural:7",), final_eval_episodes_per_goal=1)
    export(cfg, chosen, tmp_path / "exported")
    card = json.loads((tmp_path / "exported" / "config.json").read_text())["evaluation"]["procedural:7"]
    world = cfg.env.with_overrides(room="procedural:7", start="fixed", domain_randomization=False)
    expected = evaluate_policy(selected.act, world, 1)
    assert card["overall"] == expected.overall and (tmp_path / "exported" / "README.md").is_file()


@pytest.mark.parametrize(
    ("group", "field", "value", "expected"),
    [
        ("dagger", "beta", 1.5, "a probability in [0, 1]"),
        ("dagger", "beta_decay", -0.1, "a factor in [0, 1]"),
        ("dagger", "iterations", -1, "an integer >= 0"),
        ("dagger", "epochs", 0, "an integer >= 1"),
        ("warm_start", "label_clip", 0.0, "a positive bound"),
        ("warm_start", "episodes_per_goal", 0, "needs the BC round"),
    ],
)
def test_bad_dagger_settings_name_the_field(group, field, value, expected):
    with pytest.raises(ValueError, match=rf"TrainConfig\.{group}\.{field}: .*{re.escape(expected)}"):
        validate_dagger(tiny_config(**{group: {field: value}}))


def test_an_unknown_warm_start_fails_before_any_work(tmp_path):
    with pytest.raises(ValueError, match=r"warm_start\.method: expected one of \['bc', 'dagger'\], found 'dagr'"):
        train(tiny_config(tmp_path / "x", warm_start=dict(method="dagr")))
    assert not (tmp_path / "x").exists()


def test_the_v5_default_reads_the_path_hint_and_its_card_holds_the_acceptance_table():
    from recorders.expert import DEFAULT_CHECKPOINT
    from recorders.expert.checkpoint import ExpertCheckpointError, check_observation_env

    expert = load_expert(DEFAULT_CHECKPOINT)
    assert DEFAULT_CHECKPOINT.name == "v5"
    assert expert.config["training"]["algorithm"] == "DAgger on the geodesic planner"
    env = expert.config["env_config"]
    assert (env["path_hint"], env["obstacle_order"], env["physics"], env["start"]) == (
        "pursuit",
        "nearest",
        "v1",
        "random",
    )
    check_observation_env(expert, EnvConfig())  # the env's defaults are its world
    with pytest.raises(ExpertCheckpointError, match="path_hint"):
        check_observation_env(expert, EnvConfig(path_hint="none"))
    # issue 8's acceptance table, as measured and stored with the checkpoint (30 per goal in Room A / B)
    rows = next(iter(expert.config["acceptance"].values()))
    targets = {
        "room_a_fixed": 0.99,
        "room_a_random": 0.97,
        "room_b_fixed": 0.95,
        "room_b_random": 0.95,
        "procedural_random": 0.95,
    }
    for key, target in targets.items():
        assert rows[key]["overall"]["success_rate"] >= target, key
    assert rows["room_a_fixed"]["overall"]["collision_rate"] <= 0.01
    assert all(rows[k]["episodes_per_goal"] == 30 for k in targets if k != "procedural_random")
    assert rows["procedural_random"]["rooms"] == 200
