"""``lcla-eval`` end to end on tiny checkpoints: files, batched vs one-env outcomes, the Rerun recording."""

from __future__ import annotations

import json

import pytest
from eval_helpers import POLICY_TYPES, short_env
from rrd_helpers import blueprint_views

GOALS = ["green_sofa", "black_tv"]


def _eval(tmp_path, policies, **overrides):
    from models.eval.evaluate import LclaEvalConfig, run_eval

    fields = {
        "policies": [str(p) for p in policies],
        "episodes_per_goal": 1,
        "goals": GOALS,
        "env": short_env(12),
        "output_dir": tmp_path,
        "progress": False,
        "rooms": ["room_a"],
        **overrides,
    }
    return run_eval(LclaEvalConfig(**fields))


@pytest.mark.parametrize("policy_type", [*POLICY_TYPES, "expert"])
def test_two_episode_evaluation_writes_valid_files(tmp_path, policy_checkpoints, policy_type):
    path = "expert" if policy_type == "expert" else policy_checkpoints[policy_type]
    results = _eval(tmp_path, [path])
    lines = [json.loads(x) for x in (tmp_path / "main" / "episodes.jsonl").read_text().splitlines()]
    assert len(lines) == 2 and {x["goal"] for x in lines} == set(GOALS)
    for x in lines:
        assert x["policy"] == policy_type and x["room"] == "room_a" and x["protocol"] == "paper"
        assert x["is_success"] + x["collision"] + x["timeout"] == 1.0 and 0 <= x["spl"] <= 1
        assert x["prompt"] and 1 <= x["episode_steps"] <= 12
    on_disk = json.loads((tmp_path / "main" / "results.json").read_text())
    assert on_disk == json.loads(json.dumps(results))
    row = on_disk["protocols"]["paper"][policy_type]
    assert row["room_a"]["episodes"] == 2
    assert row["params"]["adapter"] > 0 and row["params"]["total"] >= row["params"]["adapter"]
    assert (row["params"]["backbone"] > 0) == (policy_type != "expert")
    ms = row["inference_ms"]
    assert ms["total"] == pytest.approx(ms["backbone"] + ms["adapter"] + ms["head"]) and ms["total"] > 0
    table = (tmp_path / "main" / "table.md").read_text()
    assert "**Ours" in table and "**Paper" in table and "| LCLA | 90.4 | 0.903 | 9.6 | 80.5 |" in table


@pytest.mark.slow
def test_batched_and_one_env_outcomes_agree(tmp_path, policy_checkpoints):
    from models.eval.agents import PolicyAgent
    from models.eval.evaluate import evaluate_agent
    from recorders.episodes import outcome

    agent = PolicyAgent.from_pretrained(policy_checkpoints["lclaa"])
    env = short_env(15)
    one = evaluate_agent(agent, env, 2, 10_000, num_envs=1, goals=GOALS)["records"]
    # One lockstep loop of 4 envs; two threads stepping 2 envs each over one shared renderer, or each with its own.
    for workers, renderers in ((1, "shared"), (2, "shared"), (2, "per_worker")):
        batched = evaluate_agent(agent, env, 2, 10_000, num_envs=4, goals=GOALS, workers=workers, renderers=renderers)[
            "records"
        ]
        assert [outcome(r) for r in one] == [outcome(r) for r in batched]
        for a, b in zip(one, batched, strict=True):
            assert a["shortest_path_length"] == b["shortest_path_length"]
            assert a["path_length"] == pytest.approx(b["path_length"], abs=1e-4)
            assert a["spl"] == pytest.approx(b["spl"], abs=1e-4)


def test_rerun_recording_has_attention_latent_error_and_the_blueprint(tmp_path, policy_checkpoints):
    import rerun.experimental as rrx

    results = _eval(tmp_path, [policy_checkpoints["lclaa"]], rerun=True, rerun_episodes=1, goals=GOALS[:1])
    (path,) = results["recordings"]
    reader = rrx.RrdReader(path)
    paths = set(reader.store().schema().entity_paths())
    assert {
        "/camera/ego",
        "/attention/ego",
        "/latent/error/lclaa",
        "/action/left",
        "/map/trajectory",
        "/map/goal",
        "/prompt",
        "/outcome",
        "/map/walls",
    } <= paths
    summary = str(reader.store().summary())
    line = next(x for x in summary.splitlines() if x.startswith("/latent/error/lclaa "))
    assert "rows=12" in line  # one latent error per step of the 12-step episode
    views = blueprint_views(path)
    assert views["camera ego"] == ("2D", "camera/ego") and views["attention (alpha)"] == ("2D", "attention")
    assert views["map"] == ("2D", "map") and views["actions"] == ("TimeSeries", "action")
    assert views["latent norms and ||z_hat - z||"][0] == "TimeSeries"
    assert views["prompt"][0] == "TextDocument" and views["outcome"][0] == "TextLog"


def test_bad_protocol_and_goal_are_one_line_errors(tmp_path):
    with pytest.raises(ValueError, match="protocols: expected entries of"):
        _eval(tmp_path, ["expert"], protocols=["paper", "sideways"])
    with pytest.raises(ValueError, match="goals: \\['nope'\\] are not goals of room_a"):
        _eval(tmp_path, ["expert"], goals=["nope"])


def test_an_expert_is_evaluated_only_in_its_own_world(tmp_path):
    """The default env is the default expert's world; expert v1 (``expert:room_a``) needs its three flags."""
    from recorders.sim import V0_WORLD

    flags = "--env.physics v0 --env.clip_obstacle_features false --env.obstacle_order xy"
    with pytest.raises(ValueError, match=rf"room_a/config.json: field 'env_config.physics' is 'v0'.*{flags}"):
        _eval(tmp_path, ["expert:room_a"], goals=GOALS[:1])
    results = _eval(tmp_path, ["expert:room_a"], goals=GOALS[:1], env=short_env(12).with_overrides(**V0_WORLD))
    assert results["protocols"]["paper"]["expert"]["room_a"]["episodes"] == 1


def test_an_lcla_checkpoint_is_evaluated_only_in_its_experts_world(tmp_path, policy_checkpoints):
    """A policy aligned to expert v1 (the results preset's control) acts in v1's world: lcla-eval refuses the
    default world in one line naming the checkpoint and v1's flags, before any episode (it ran silently before)."""
    import shutil

    checkpoint = tmp_path / "lclaa_v1"
    shutil.copytree(policy_checkpoints["lclaa"], checkpoint)
    config = json.loads((checkpoint / "config.json").read_text())
    (checkpoint / "config.json").write_text(json.dumps({**config, "expert_path": "v1"}))
    with pytest.raises(ValueError, match=rf"^{checkpoint}: its expert .*room_a/config.json: .*--env.physics v0"):
        _eval(tmp_path / "out", [str(checkpoint)], goals=GOALS[:1])
    assert not list(tmp_path.rglob("episodes.jsonl"))


@pytest.mark.slow
def test_lcla_eval_plays_identical_episodes_for_every_num_envs(tmp_path, policy_checkpoints):
    """``lcla-eval --exact_batching=true`` runs every policy call on exactly 8 rows, so it writes the same
    episodes, every field bit for bit, with 1 env, with 4 envs stepping together and with 4 envs in two threads
    of 2 (``--workers=2``), on any CPU: no BLAS mode is asked for."""
    lines = {}
    for num_envs, workers in ((1, 1), (4, 1), (4, 2)):
        out = tmp_path / f"n{num_envs}w{workers}"
        _eval(
            out,
            [policy_checkpoints["lclaa"]],
            episodes_per_goal=2,
            env=short_env(8),
            num_envs=num_envs,
            workers=workers,
            exact_batching=True,
        )
        lines[num_envs, workers] = (out / "main" / "episodes.jsonl").read_text().splitlines()
    assert len(lines[1, 1]) == 4 and lines[1, 1] == lines[4, 1] == lines[4, 2]


@pytest.mark.parametrize("policy_type", [*POLICY_TYPES, "expert"])
def test_a_row_gets_the_same_action_at_every_position_of_a_fixed_size_call(policy_checkpoints, policy_type):
    """What ``--exact_batching`` relies on, probed on each agent's whole forward: at a fixed row count a row's
    action does not depend on its position or neighbours; and ``FixedRowsAgent`` hands back the live rows."""
    import numpy as np

    from models.eval.evaluate import exact_agent, load_agent
    from recorders.agents import EXACT_BATCH_ROWS, FixedRowsAgent, Observation, rows_are_independent

    agent = load_agent("expert" if policy_type == "expert" else str(policy_checkpoints[policy_type]))
    rng = np.random.default_rng(1)
    obs = Observation(
        images=rng.integers(0, 256, (11, 64, 64, 3), dtype=np.uint8),
        prompts=[f"Go to the thing {i}." for i in range(11)],
        states=rng.standard_normal((11, 159)).astype(np.float32),
    )
    first = Observation(obs.images[:4], obs.prompts[:4], obs.states[:4])
    assert rows_are_independent(agent, first, EXACT_BATCH_ROWS)
    wrapped = exact_agent(agent, short_env(8))
    assert isinstance(wrapped, FixedRowsAgent) and wrapped.name == agent.name
    actions = wrapped.act(obs)  # 11 rows: a chunk of 8 and a padded chunk of 3
    assert actions.shape == (11, 2) and len(wrapped.analyse(obs)) == 11
    alone = np.concatenate(
        [wrapped.act(Observation(obs.images[i : i + 1], obs.prompts[i : i + 1], obs.states[i : i + 1])) for i in (0, 9)]
    )
    assert np.array_equal(alone, actions[[0, 9]])


def test_exact_batching_refuses_an_agent_whose_rows_mix():
    """An agent whose action for a row reads the other rows (here: the batch mean) cannot give num_envs-independent
    episodes: ``--exact_batching`` says so in one line instead of playing them."""
    from models.eval.evaluate import exact_agent
    from recorders.agents import StateAgent

    agent = StateAgent(lambda states: (states - states.mean(0))[:, :2], "mixer")
    with pytest.raises(ValueError, match=r"^exact_batching: on this machine mixer's action for a row changes"):
        exact_agent(agent, short_env(8))
