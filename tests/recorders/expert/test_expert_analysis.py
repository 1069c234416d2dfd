"""Latent analysis: Lipschitz estimates are consistent with the network's bound; noise is what it says."""

import numpy as np
import pytest
import torch

from recorders.expert import FrozenExpert
from recorders.expert.analysis import format_table, lipschitz, noisy_latent_policy, rollout_states


@pytest.fixture(scope="module")
def expert():
    return FrozenExpert.random(seed=0)


@pytest.fixture(scope="module")
def states(expert):
    return rollout_states(expert, "room_a", episodes_per_goal=1)[::10]


def spectral_bound(expert, tap: int) -> float:
    """Product of the spectral norms of the head's linear layers (ELU and the clip are 1-Lipschitz)."""
    actor = expert.actor
    layers = [layer[0] for layer in actor.hidden[actor.tap_index(tap) + 1 :]] + [actor.head]
    return float(np.prod([torch.linalg.matrix_norm(m.weight, ord=2).item() for m in layers]))


def test_rollout_states_are_real_observations(states):
    assert states.ndim == 2 and states.shape[1] == 159 and len(states) > 50


@pytest.mark.parametrize("tap", [512, 256, 128])
def test_empirical_lipschitz_never_exceeds_the_networks_bound(expert, states, tap):
    est = lipschitz(expert, states, tap, pairs=2000, jacobian_samples=16, rng=np.random.default_rng(0))
    bound = spectral_bound(expert, tap)
    assert 0 < est["pairwise_median"] <= est["pairwise_max"] <= bound + 1e-6
    assert est["jacobian_spectral_max"] <= bound + 1e-5
    assert est["num_latents"] == len(states)


def test_zero_noise_policy_is_the_expert_and_noise_moves_actions(expert, states):
    clean = noisy_latent_policy(expert, 256, 0.0, np.random.default_rng(0))
    np.testing.assert_array_equal(clean(states), expert.act(states))
    noisy = noisy_latent_policy(expert, 256, 3.0, np.random.default_rng(0))
    assert not np.array_equal(noisy(states), expert.act(states))


def test_table_lists_every_tap_and_sigma():
    report = {
        "lipschitz": {
            str(t): {
                "pairwise_max": 0.1,
                "pairwise_median": 0.05,
                "jacobian_spectral_max": 0.2,
                "jacobian_spectral_mean": 0.1,
                "latent_norm_mean": 3.0,
            }
            for t in (512, 256, 128)
        },
        "latent_noise": {
            "tap": 256,
            "episodes_per_goal": 2,
            "by_sigma": {
                str(s): {"success_rate": 1.0, "spl": 0.9, "collision_rate": 0.0} for s in (0.0, 1.0, 2.0, 3.0)
            },
        },
        "paper": {"noise_success_rate": {"1": 1.0, "2": 0.88, "3": 0.755}},
    }
    table = format_table(report)
    assert all(f"  {t} " in table for t in ("512", "256", "128"))
    assert "   3.0 " in table and "0.755" in table
