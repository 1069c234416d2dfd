"""LCLAA, PELA and LCBC on tiny real backbones and the shipped expert: shapes, freezing, loss terms,
checkpoints and the one-line refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from policy_helpers import FAMILIES, POLICY_TYPES, tiny_policy_config

from lcla_data import schema


def build(policy_type: str, backbone_dir, **overrides):
    from lerobot.policies.factory import get_policy_class

    config = tiny_policy_config(policy_type, backbone_dir, **overrides)  # imports models.policies: registers
    return get_policy_class(policy_type)(config)


@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize("policy_type", POLICY_TYPES)
def test_outputs_have_the_documented_shapes_for_each_backbone_family(backbone_dirs, frame_batch, family, policy_type):
    policy = build(policy_type, backbone_dirs[family])
    n = frame_batch["action"].shape[0]
    assert policy.select_action(frame_batch).shape == (n, 2)
    chunk = policy.predict_action_chunk(frame_batch)
    assert chunk.shape == (n, 1, 2) and chunk.abs().max() <= 1.0
    features = policy.batch_features(frame_batch, schema.image_key())
    outputs = policy.predict(features)
    dims = policy.backbone.dims
    if policy_type == "lcbc":
        assert outputs["action_logits"].shape == (n, 2)
    else:
        assert outputs["z_hat"].shape == (n, policy.config.latent_dim)
    if policy_type != "pela":  # alpha: a distribution over the patches, exposed per step
        assert outputs["alpha"].shape == (n, dims.num_patches)
        torch.testing.assert_close(outputs["alpha"].sum(-1), torch.ones(n))
        assert policy.last_alpha.shape == (n, dims.num_patches)


@pytest.mark.parametrize("policy_type", POLICY_TYPES)
def test_only_adapter_parameters_train_and_frozen_weights_stay_bit_identical(backbone_dir, frame_batch, policy_type):
    policy = build(policy_type, backbone_dir)
    backbone_before = {k: v.clone() for k, v in policy.backbone.state_dict().items()}
    expert_before = None if policy.expert is None else {k: v.clone() for k, v in policy.expert.state_dict().items()}
    adapter_before = {k: v.clone() for k, v in policy.state_dict().items()}
    optimizer = torch.optim.AdamW(policy.get_optim_params(), lr=1e-2)
    policy.train()
    loss, logs = policy.forward(frame_batch)
    loss.backward()
    assert all(p.grad is not None for p in policy.parameters())
    assert not any(p.requires_grad for p in policy.backbone.parameters())
    optimizer.step()
    assert all(torch.equal(v, backbone_before[k]) for k, v in policy.backbone.state_dict().items())
    if expert_before is not None:
        assert not any(p.requires_grad for p in policy.expert.parameters())
        assert all(torch.equal(v, expert_before[k]) for k, v in policy.expert.state_dict().items())
    assert any(not torch.equal(v, adapter_before[k]) for k, v in policy.state_dict().items())
    assert logs["views"] == 5  # the frame and its four augmented views, folded into the batch


def test_alignment_loss_terms_equal_a_direct_computation(backbone_dir):
    from models.policies.common.loss import alignment_loss

    policy = build("lclaa", backbone_dir)
    gen = torch.Generator().manual_seed(0)
    z_hat, z = torch.randn(5, 256, generator=gen), torch.randn(5, 256, generator=gen)
    tau = 0.1
    total, terms = alignment_loss(z_hat, z, policy.expert.logits, tau, 0.8, 1.0)

    a = (z_hat / z_hat.norm(dim=1, keepdim=True)).double().numpy()
    b = (z / z.norm(dim=1, keepdim=True)).double().numpy()
    sim = a @ b.T / tau
    row = -np.mean([sim[i, i] - np.log(np.exp(sim[i]).sum()) for i in range(5)])
    col = -np.mean([sim[i, i] - np.log(np.exp(sim[:, i]).sum()) for i in range(5)])
    actor = policy.expert.actor
    with torch.no_grad():

        def logits(x):  # the 256 tap's suffix, written out: Linear+ELU to 128, then the head, no clamp
            return actor.head(torch.nn.functional.elu(actor.hidden[2][0](x)))

        action = ((logits(z_hat) - logits(z)) ** 2).mean()
    np.testing.assert_allclose(float(terms["contrastive"]), (row + col) / 2, rtol=1e-5)
    np.testing.assert_allclose(float(terms["latent_mse"]), float(((z_hat - z) ** 2).mean()), rtol=1e-6)
    np.testing.assert_allclose(float(terms["action_consistency"]), float(action), rtol=1e-5)
    expected = 0.8 * (row + col) / 2 + 0.2 * float(((z_hat - z) ** 2).mean()) + float(action)
    np.testing.assert_allclose(float(total), expected, rtol=1e-5)


def test_info_nce_treats_other_views_of_the_same_frame_as_neither_positive_nor_negative():
    from models.policies.common.loss import symmetric_info_nce

    z = torch.randn(3, 16)
    z_hat = torch.cat([z, z]) + 0.01 * torch.randn(6, 16)  # two views per frame, both near their target
    targets, ids = torch.cat([z, z]), torch.arange(3).repeat(2)
    unmasked = symmetric_info_nce(z_hat, targets, 0.1)
    masked = symmetric_info_nce(z_hat, targets, 0.1, ids)
    assert masked < 0.05 < unmasked  # unmasked, the duplicate target caps each row near log 2


def test_action_consistency_has_gradient_where_the_clamp_saturates(backbone_dir):
    policy = build("lclaa", backbone_dir)
    gen = torch.Generator().manual_seed(0)
    z = torch.randn(256, 256, generator=gen) * 50  # far out: many rows saturate the clamp on both wheels
    z_hat = z + torch.randn(z.shape, generator=gen)
    saturated = policy.expert.act(z).abs().eq(1.0).all(dim=1) & policy.expert.act(z_hat).abs().eq(1.0).all(dim=1)
    assert saturated.sum() >= 4  # the clamped actions of these rows carry no gradient at all
    z, z_hat = z[saturated], z_hat[saturated].requires_grad_(True)
    loss = torch.nn.functional.mse_loss(policy.expert.logits(z_hat), policy.expert.logits(z))
    loss.backward()
    assert z_hat.grad.abs().sum() > 0


def test_targets_from_the_privileged_state_equal_the_recorded_latents(backbone_dir, frame_batch):
    policy = build("lclaa", backbone_dir)
    without = {k: v for k, v in frame_batch.items() if not k.startswith("expert.")}
    computed = policy.with_targets(without)[policy.config.latent_key]
    torch.testing.assert_close(computed, frame_batch[policy.config.latent_key], atol=1e-4, rtol=1e-4)


@pytest.mark.parametrize("policy_type", POLICY_TYPES)
def test_save_and_load_give_identical_actions_and_only_adapter_weights(
    backbone_dir, frame_batch, tmp_path, policy_type
):
    from lerobot.policies.factory import get_policy_class
    from safetensors import safe_open

    policy = build(policy_type, backbone_dir).eval()
    policy.save_pretrained(tmp_path)
    loaded = get_policy_class(policy_type).from_pretrained(tmp_path)
    torch.testing.assert_close(loaded.select_action(frame_batch), policy.select_action(frame_batch), rtol=0, atol=0)
    with safe_open(tmp_path / "model.safetensors", "pt") as f:
        keys = set(f.keys())
    assert keys == set(policy.state_dict())
    assert not any(k.startswith(("backbone", "expert")) for k in keys)
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["backbone"] == str(backbone_dir) and config["backbone_hash"] == policy.backbone.weights_hash()
    if policy.expert is not None:
        assert config["expert_hash"] == policy.expert.weights_hash() and config["latent_dim"] == 256


def test_parameter_counts_at_siglip2_base_dims_are_near_the_papers():
    from models.policies.common.modeling_common import mlp
    from models.policies.lcbc.configuration_lcbc import LCBCConfig
    from models.policies.lclaa.adapter import LCLAAAdapter
    from models.policies.lclaa.configuration_lclaa import LCLAAConfig
    from models.policies.pela.configuration_pela import PELAConfig

    def count(*modules):
        return sum(p.numel() for m in modules for p in m.parameters()) / 1e6

    lclaa = count(LCLAAAdapter.from_config(LCLAAConfig(device="cpu"), 768, 768, 256))
    pela_cfg = PELAConfig(device="cpu")
    pela = count(mlp([2 * 768, *pela_cfg.hidden_dims, 256]))
    c = LCBCConfig(device="cpu")
    lcbc = count(LCLAAAdapter.from_config(c, 768, 768, c.encoder_dim), mlp([c.encoder_dim, c.head_hidden_dim, 2]))
    for ours, paper in ((lclaa, 13.0), (pela, 1.2), (lcbc, 13.7)):  # paper Table 1, backbone excluded
        assert abs(ours - paper) / paper < 0.1, (ours, paper)


def test_a_checkpoint_refuses_a_backbone_with_other_weights(backbone_dir, tmp_path):
    from models.backbones import save_tiny_backbone
    from models.policies.common.frozen import PolicyCheckpointError
    from models.policies.lclaa.modeling_lclaa import LCLAAPolicy

    build("lclaa", backbone_dir).save_pretrained(tmp_path / "ckpt")
    other = save_tiny_backbone(tmp_path / "other", "siglip", seed=1)
    config = json.loads((tmp_path / "ckpt" / "config.json").read_text())
    (tmp_path / "ckpt" / "config.json").write_text(json.dumps({**config, "backbone": str(other)}))
    with pytest.raises(PolicyCheckpointError, match=r"policy\.backbone_hash: .*trained against backbone") as err:
        LCLAAPolicy.from_pretrained(tmp_path / "ckpt")
    assert "\n" not in str(err.value)


def test_a_checkpoint_refuses_an_expert_with_other_weights(backbone_dir, tmp_path):
    from models.policies.common.frozen import PolicyCheckpointError
    from models.policies.lclaa.modeling_lclaa import LCLAAPolicy
    from recorders.expert import FrozenExpert, save_expert

    build("lclaa", backbone_dir).save_pretrained(tmp_path / "ckpt")
    save_expert(FrozenExpert.random(seed=3), tmp_path / "other_expert")
    with pytest.raises(PolicyCheckpointError, match=r"policy\.expert_hash: .*trained against expert") as err:
        LCLAAPolicy.from_pretrained(tmp_path / "ckpt", cli_overrides=[f"--expert_path={tmp_path / 'other_expert'}"])
    assert "\n" not in str(err.value)


def test_a_checkpoint_refuses_another_latent_width(backbone_dir, tmp_path):
    from models.policies.common.frozen import PolicyCheckpointError
    from models.policies.lclaa.modeling_lclaa import LCLAAPolicy

    build("lclaa", backbone_dir).save_pretrained(tmp_path / "ckpt")
    with pytest.raises(PolicyCheckpointError, match=r"policy\.latent_dim: the checkpoint .* 256, not 128") as err:
        LCLAAPolicy.from_pretrained(tmp_path / "ckpt", cli_overrides=["--latent_dim=128"])
    assert "\n" not in str(err.value)


def test_a_latent_width_that_is_not_an_expert_tap_is_refused():
    from models.policies.lclaa.configuration_lclaa import LCLAAConfig

    with pytest.raises(ValueError, match=r"policy\.latent_dim: expected one of \(512, 256, 128\), found 64"):
        LCLAAConfig(device="cpu", latent_dim=64)


@pytest.mark.parametrize("policy_type", POLICY_TYPES)
def test_cached_features_in_the_batch_give_the_same_loss_and_actions_as_images(backbone_dir, frame_batch, policy_type):
    from models.policies.common.views import TEXT_KEY, TEXT_POOLED_KEY, patches_key, pooled_key

    policy = build(policy_type, backbone_dir).eval()
    cached = {k: v for k, v in frame_batch.items() if not k.startswith("observation.images.")}
    for key in policy.config.train_views:
        patches, pooled = policy.backbone.encode_images(frame_batch[key])
        cached[patches_key(key)], cached[pooled_key(key)] = patches, pooled
    cached[TEXT_KEY], cached[TEXT_POOLED_KEY] = policy.backbone.encode_text(frame_batch["task"])
    with torch.no_grad():
        torch.testing.assert_close(policy.forward(cached)[0], policy.forward(frame_batch)[0])
        torch.testing.assert_close(policy.select_action(cached), policy.select_action(frame_batch))


def test_gumbel_noise_perturbs_alpha_in_training_only_and_attend_patches_is_an_ablation_switch():
    from models.policies.lclaa.adapter import LCLAAAdapter

    torch.manual_seed(0)
    patches, text = torch.randn(2, 16, 24), torch.randn(2, 20)
    noisy = LCLAAAdapter(
        24, 20, 256, hidden_dim=32, num_heads=2, num_queries=2, num_blocks=1, score_hidden_dim=32, gumbel_noise=True
    )
    noisy.train()
    assert not torch.allclose(noisy(patches, text)[1], noisy(patches, text)[1])
    noisy.eval()
    torch.testing.assert_close(noisy(patches, text)[1], noisy(patches, text)[1])
    over_patches = LCLAAAdapter(
        24, 20, 256, hidden_dim=32, num_heads=2, num_queries=2, num_blocks=1, score_hidden_dim=32, attend="patches"
    ).eval()
    z_hat, alpha = over_patches(patches, text)
    assert z_hat.shape == (2, 256) and alpha.shape == (2, 16)


def test_lcbc_loss_is_the_action_mse_of_its_own_head(backbone_dir, frame_batch):
    policy = build("lcbc", backbone_dir).eval()
    assert policy.expert is None  # no expert at deployment or in training
    camera_only = {k: v for k, v in frame_batch.items() if "_aug" not in k}
    with torch.no_grad():
        loss, logs = policy.forward(camera_only)
        logits = policy.predict(policy.batch_features(camera_only, schema.image_key()))["action_logits"]
    torch.testing.assert_close(loss, ((logits - frame_batch["action"]) ** 2).mean())
    assert logs["views"] == 1
