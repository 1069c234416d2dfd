"""SR / SPL / collision aggregation on hand-made episode records (``recorders.metrics``)."""

from __future__ import annotations

import math

import pytest

from recorders.metrics import episode_record, spl, summarise


def _ep(success: bool, collision: bool, path: float, shortest: float, steps: int = 100) -> dict:
    return {
        "is_success": success,
        "collision": collision,
        "timeout": not (success or collision),
        "episode_steps": steps,
        "path_length": path,
        "shortest_path_length": shortest,
    }


def test_spl_edge_cases():
    assert spl(False, 3.0, 3.0) == 0.0  # failure -> 0, even on the shortest path
    assert spl(True, 3.0, 6.0) == pytest.approx(0.5)
    assert spl(True, 3.0, 2.0) == 1.0  # a path shorter than the geodesic is capped at 1
    assert spl(True, 0.0, 0.4) == 1.0  # started inside the success region


def test_summarise_hand_made_records():
    episodes = [
        _ep(True, False, 4.0, 2.0, 50),
        _ep(True, False, 1.0, 2.0, 70),
        _ep(False, True, 0.5, 2.0, 10),
        _ep(False, False, 3.0, 2.0, 450),
    ]
    s = summarise(episodes)
    assert s["success_rate"] == pytest.approx(0.5)
    assert s["spl"] == pytest.approx((0.5 + 1.0 + 0 + 0) / 4)
    assert s["collision_rate"] == pytest.approx(0.25)
    assert s["timeout_rate"] == pytest.approx(0.25)
    assert s["mean_steps"] == pytest.approx(145.0)
    assert s["episodes"] == 4
    assert math.isnan(summarise([])["success_rate"]) and summarise([])["episodes"] == 0


def test_episode_record_recomputes_spl_and_names_missing_fields():
    info = {**_ep(True, False, 5.0, 2.5), "spl": 0.9}
    assert episode_record(info)["spl"] == pytest.approx(0.5)
    with pytest.raises(KeyError, match="path_length"):
        episode_record(
            {"is_success": True, "collision": False, "timeout": False, "episode_steps": 3, "shortest_path_length": 1.0}
        )


def test_env_spl_agrees_with_the_metric():
    """A real episode's final info: the env's SPL is the metric's."""
    from recorders.sim import EnvConfig, make_env

    env = make_env(EnvConfig(domain_randomization=False, episode_seconds=0.5))
    env.reset(seed=0)
    info: dict = {}
    for _ in range(100):
        _, _, term, trunc, info = env.step([0.6, 0.6])
        if term or trunc:
            break
    assert info["spl"] == spl(info["is_success"], info["shortest_path_length"], info["path_length"])
