"""``models.eval.inference``: the eval-time forms of the backbone's layers compute the original function to float
rounding, keep every weight, and ``PolicyAgent`` acts as the training-time forward pass does."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from eval_helpers import POLICY_TYPES, TINY


@pytest.fixture(scope="module")
def tiny_backbones(tmp_path_factory):
    from models.backbones import save_tiny_backbone

    root = tmp_path_factory.mktemp("inference-backbones")
    return {family: save_tiny_backbone(root / family, family) for family in ("siglip", "clip")}


def _images(count: int, size: int = 64) -> np.ndarray:
    return np.random.default_rng(count).integers(0, 256, (count, size, size, 3), dtype=np.uint8)


def test_rewritten_layers_equal_the_originals_and_fall_back_under_autograd():
    import torch.nn.functional as F

    from models.eval.inference import PatchwiseConv2d, SigmoidGELUTanh

    torch.manual_seed(0)
    x = 4 * torch.randn(3, 7, 96)
    with torch.no_grad():
        torch.testing.assert_close(SigmoidGELUTanh()(x), F.gelu(x, approximate="tanh"), rtol=1e-6, atol=1e-6)
    conv = torch.nn.Conv2d(3, 16, 8, stride=8)
    image = torch.randn(2, 3, 32, 24)
    with torch.no_grad():
        expected = conv(image)
        conv.__class__ = PatchwiseConv2d
        torch.testing.assert_close(conv(image), expected, rtol=1e-5, atol=1e-5)
    x.requires_grad_(True)  # training: the original kernels, so autograd records them
    SigmoidGELUTanh()(x).sum().backward()
    assert x.grad is not None and torch.isfinite(x.grad).all()


@pytest.mark.parametrize("family", ["siglip", "clip"])
def test_a_sped_up_backbone_gives_the_same_features_and_keeps_its_weights(tiny_backbones, family):
    from models.backbones import load_backbone
    from models.eval.inference import encode_images, pixel_values, speed_up_backbone

    plain, fast = load_backbone(tiny_backbones[family]), load_backbone(tiny_backbones[family])
    counts = speed_up_backbone(fast)
    assert counts["patch_conv"] == 1 and (counts["gelu_tanh"] > 0) == (family == "siglip")  # CLIP: quick_gelu
    assert (counts["fused_qkv"] > 0) == (family == "siglip")  # SigLIP's vision self-attention only
    assert speed_up_backbone(fast) == {"gelu_tanh": 0, "patch_conv": 0, "fused_qkv": 0}  # idempotent
    assert list(fast.model.state_dict()) == list(plain.model.state_dict())
    assert fast.weights_hash() == plain.weights_hash() and fast.fingerprint() == plain.fingerprint()
    images = torch.from_numpy(_images(5))
    (patches, pooled_features), (ref_patches, ref_pooled) = fast.encode_images(images), plain.encode_images(images)
    torch.testing.assert_close(patches, ref_patches, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(pooled_features, ref_pooled, rtol=1e-5, atol=1e-5)
    for size in (64, 32, 24):  # larger than, equal to and smaller than the backbone's 32^2: bit for bit
        frames = _images(3, size)
        fast_pixels = pixel_values(fast, frames)
        assert (fast_pixels is None) == (family == "clip")  # CLIP's processor crops: its own path
        if fast_pixels is not None:
            assert torch.equal(fast_pixels, fast.preprocess_images(frames)["pixel_values"])
    for pooled in (True, False):
        ours = encode_images(fast, images, pooled=pooled)
        assert torch.equal(ours[0], patches)
        if pooled or family == "clip":  # the MAP head is skipped for SigLIP only
            assert torch.equal(ours[1], pooled_features)
        else:
            assert ours[1] is None


@pytest.mark.parametrize("policy_type", POLICY_TYPES)
def test_policy_agent_acts_as_the_training_time_forward_pass(tiny_backbones, policy_type):
    """PolicyAgent (rewritten backbone, LCLAA's fused patch attention, no MAP head where unread) against the same
    weights in training mode over an untouched backbone: the same actions at batch 1 and 6, to float rounding."""
    from lerobot.configs import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class

    import models.policies  # noqa: F401
    from models.backbones import load_backbone
    from models.eval.agents import PolicyAgent
    from recorders.episodes import Observation

    path = tiny_backbones["siglip"]
    config = PreTrainedConfig.get_choice_class(policy_type)(backbone=str(path), device="cpu", **TINY[policy_type])
    torch.manual_seed(0)
    reference = get_policy_class(policy_type)(config, backbone=load_backbone(path)).train()  # dropout 0: no noise
    policy = get_policy_class(policy_type)(config, backbone=load_backbone(path))
    policy.load_state_dict(reference.state_dict())
    agent = PolicyAgent(policy)
    for count in (1, 6):
        images = _images(count)
        prompts = ["go to the green sofa", "find the black tv", "walk to the white bed"][:count] * (count // 3 or 1)
        with torch.no_grad():
            features = reference.batch_features({"img": torch.from_numpy(images), "task": prompts}, "img")
            expected = reference.action_from_outputs(reference.predict(features)).numpy()
        actions = agent.act(Observation(images=images, prompts=prompts, states=np.zeros((count, 159), np.float32)))
        np.testing.assert_allclose(actions, expected, rtol=1e-5, atol=1e-6)
