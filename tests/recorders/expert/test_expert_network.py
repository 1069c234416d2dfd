"""The expert's frozen latent interface: taps, shapes, types, determinism, no trainable parameters."""

import numpy as np
import pytest
import torch

from recorders.expert import LATENT_TAPS, OBS_DIM, ExpertActor, FrozenExpert
from recorders.sim import make_env


@pytest.fixture(scope="module")
def expert():
    return FrozenExpert.random(seed=0)


@pytest.fixture(scope="module")
def states():
    """Real observations from the env (not random vectors), a few hundred of them."""
    env = make_env("room_a")
    obs, _ = env.reset(seed=0)
    rows, rng = [obs], np.random.default_rng(0)
    for _ in range(299):
        obs, _, term, trunc, _ = env.step(rng.uniform(-1, 1, 2))
        rows.append(obs)
        if term or trunc:
            obs, _ = env.reset()
    env.close()
    return np.stack(rows).astype(np.float32)


def test_latent_taps_are_the_papers_three_widths():
    assert LATENT_TAPS == (512, 256, 128)


def test_actor_is_159_512_256_128_2_with_elu():
    actor = ExpertActor()
    linears = [m for m in actor.modules() if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(159, 512), (512, 256), (256, 128), (128, 2)]
    assert all(isinstance(layer[1], torch.nn.ELU) for layer in actor.hidden)


@pytest.mark.parametrize("tap", LATENT_TAPS)
def test_act_from_latent_of_encode_reproduces_act(expert, states, tap):
    z = expert.encode(states, tap)
    assert z.shape == (len(states), tap)
    np.testing.assert_allclose(expert.act_from_latent(z, tap), expert.act(states), rtol=0, atol=1e-6)


def test_encode_all_matches_each_encode_in_one_pass(expert, states):
    all_z = expert.encode_all(states)
    assert sorted(all_z) == sorted(LATENT_TAPS)
    for tap, z in all_z.items():
        np.testing.assert_array_equal(z, expert.encode(states, tap))


def test_latent_is_the_activation_after_the_layers_elu(expert, states):
    x = torch.as_tensor(states) / expert.actor.obs_scale
    h512 = torch.nn.functional.elu(expert.actor.hidden[0][0](x))
    np.testing.assert_allclose(expert.encode(states, 512), h512.numpy(), atol=1e-6)


def test_torch_in_torch_out_and_numpy_in_numpy_out(expert, states):
    t = expert.encode(torch.as_tensor(states), 256)
    assert isinstance(t, torch.Tensor) and t.shape == (len(states), 256)
    a = expert.act(states)
    assert isinstance(a, np.ndarray) and a.shape == (len(states), 2) and a.dtype == np.float32
    np.testing.assert_array_equal(t.numpy(), expert.encode(states, 256))


def test_a_single_state_gives_unbatched_outputs(expert, states):
    assert expert.encode(states[0], 128).shape == (128,)
    assert expert.act(states[0]).shape == (2,)
    assert expert.act_from_latent(expert.encode(states[0], 256), 256).shape == (2,)
    np.testing.assert_array_equal(expert.act(states[0]), expert.act(states[:1])[0])


def test_actions_lie_in_the_env_box(expert, states):
    a = expert.act(states * 50)  # far outside the training range
    assert a.min() >= -1.0 and a.max() <= 1.0


def test_frozen_expert_has_no_trainable_parameters_and_is_in_eval_mode(expert):
    assert expert.num_parameters() > 200_000
    assert not any(p.requires_grad for p in expert.actor.parameters())
    assert not expert.actor.training
    out = expert.act(torch.zeros(1, OBS_DIM, requires_grad=True))
    assert not out.requires_grad


def test_random_expert_is_reproducible_per_seed_and_leaves_global_rng_alone(states):
    torch.manual_seed(123)
    before = torch.rand(1)
    torch.manual_seed(123)
    a, b = FrozenExpert.random(seed=7), FrozenExpert.random(seed=7)
    assert torch.equal(torch.rand(1), before)
    np.testing.assert_array_equal(a.act(states), b.act(states))
    assert not np.array_equal(a.act(states), FrozenExpert.random(seed=8).act(states))


def test_unknown_tap_and_wrong_widths_are_refused_with_the_expected_values(expert, states):
    with pytest.raises(ValueError, match=r"latent_dim: expected one of \(512, 256, 128\), found 64"):
        expert.encode(states, 64)
    with pytest.raises(ValueError, match=r"state: expected shape \(159,\) or \(N, 159\), found \(3, 158\)"):
        expert.act(np.zeros((3, 158), np.float32))
    with pytest.raises(ValueError, match=r"latent \(d_z=256\): expected shape"):
        expert.act_from_latent(np.zeros((3, 128), np.float32), 256)
