"""The gap measurements of ``models.results_analysis`` on a tiny recording: the oracle's offline fit and its
on-policy rounds, and DAgger's mixed rollouts on the privileged state."""

from __future__ import annotations

import numpy as np
import pytest

from lcla_data import schema
from models import results_analysis as gap
from recorders.sim.config import EnvConfig

SHORT = EnvConfig(domain_randomization=False, episode_seconds=12 / schema.FPS, start_max_path_fraction=None)


def test_an_expert_driven_rollout_visits_the_states_the_env_returns():
    from recorders.expert import load_expert
    from recorders.sim.env import ObjectNavEnv

    expert = load_expert(None)
    visited = gap.drive_mixed(lambda obs: pytest.fail("beta 1: the policy never acts"), expert, 1.0, 30, 7, env=SHORT)
    assert len(visited["states"]) >= 30 and visited["episodes"] >= 3  # 12-step episodes until 30 states
    env = ObjectNavEnv(config=EnvConfig(**{**SHORT.__dict__, "room": "room_a", "start": "random"}))
    first, _ = env.reset(seed=7)
    np.testing.assert_array_equal(visited["states"][0], first)


def test_a_policy_driven_rollout_executes_the_policys_actions():
    from recorders.expert import load_expert

    calls = []

    def still(obs):
        calls.append(len(obs))
        return np.zeros((len(obs), 2), np.float32)  # standing still: every episode times out

    visited = gap.drive_mixed(still, load_expert(None), 0.0, 24, 3, env=SHORT)
    assert len(calls) == len(visited["states"]) == 24 and visited["success_rate"] == 0.0
    np.testing.assert_allclose(visited["states"][0][:2], visited["states"][11][:2], atol=1e-3)  # it did not move


@pytest.mark.slow
def test_oracle_rounds_add_their_visited_states_and_evaluate_each_round(shared_dataset, tmp_path):
    result = gap.oracle_online(
        str(shared_dataset),
        tmp_path,
        epochs=1,
        batch_size=16,
        episodes_per_goal=1,
        protocols=["paper"],
        seed=5,
        rounds=2,
        frames_per_round=20,
        env=SHORT,
        max_goals=1,
    )
    rounds = result["rounds"]
    assert [r["round"] for r in rounds] == [0, 1, 2] and [r["beta"] for r in rounds] == [None, 0.5, 0.25]
    assert rounds[0]["aggregate_frames"] == 60  # the tiny recording's three 20-frame episodes
    for before, row in zip(rounds, rounds[1:], strict=False):
        assert row["frames_added"] >= 20 and row["aggregate_frames"] == before["aggregate_frames"] + row["frames_added"]
    for row in rounds:
        assert -1.0 <= row["train_latent_cosine"] <= 1.0
        assert set(row["sr"]["paper"]) == {"room_a", "room_b"} and row["sr"]["paper"]["room_a"]["episodes"] == 1

    from models.online import oracle_table  # the table lcla-align-online --oracle_json writes beside its rounds

    table = oracle_table({"result": result})  # as make results stores it (a stage marker)
    assert table.count("\n| ") == 4 and "| 0 | offline | 60 |" in table and "| 2 | 0.25 |" in table
