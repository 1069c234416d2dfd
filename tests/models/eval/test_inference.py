"""``models.eval.inference``: every eval-time form in the registry computes its stock module's function to float
rounding and keeps every weight, on every backbone family; ``PolicyAgent`` acts as the training-time forward pass
does, and ``fast_backbone=False`` leaves transformers' modules as they are."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from eval_helpers import POLICY_TYPES, TINY

import models.policies  # noqa: F401  (registers the policy types)
from models.backbones import load_backbone, save_tiny_backbone
from models.eval.agents import PolicyAgent
from models.eval.evaluate import load_agent
from models.eval.inference import encode_images, fast_forms, pixel_values, speed_up_backbone
from recorders.agents import Observation

FORM_NAMES = ["gelu_tanh", "patch_conv", "fused_qkv"]  # the registry's entries, in its order
# The registry's forms each family's tiny backbone holds (SigLIP2 NaFlex embeds patches with a Linear, CLIP's
# activation is quick_gelu, only SigLIP's vision tower has SiglipAttention).
FAMILY_FORMS = {
    "siglip": {"gelu_tanh", "patch_conv", "fused_qkv"},
    "siglip2": {"gelu_tanh"},
    "clip": {"patch_conv"},
}


@pytest.fixture(scope="module")
def tiny_backbones(tmp_path_factory):
    root = tmp_path_factory.mktemp("inference-backbones")
    return {family: save_tiny_backbone(root / family, family) for family in FAMILY_FORMS}


def _images(count: int, size: int = 64) -> np.ndarray:
    return np.random.default_rng(count).integers(0, 256, (count, size, size, 3), dtype=np.uint8)


def _stock_module(name: str) -> tuple[torch.nn.Module, tuple[int, ...]]:
    """A stock module of registry entry ``name`` (built from a tiny random config, no download) and an input
    shape without its batch dimension."""
    from transformers import SiglipVisionConfig
    from transformers.activations import ACT2FN
    from transformers.models.siglip.modeling_siglip import SiglipAttention

    if name == "gelu_tanh":
        return ACT2FN["gelu_pytorch_tanh"], (7, 96)
    if name == "patch_conv":
        return torch.nn.Conv2d(3, 16, 8, stride=8), (3, 32, 24)
    config = SiglipVisionConfig(hidden_size=32, num_attention_heads=4, intermediate_size=64)
    config._attn_implementation = "sdpa"  # as a loaded backbone's
    return SiglipAttention(config), (16, 32)


def _output(module: torch.nn.Module, x: torch.Tensor, **kwargs) -> torch.Tensor:
    out = module(x, **kwargs)
    return out[0] if isinstance(out, tuple) else out  # an attention's (output, weights)


def test_the_registry_names_each_stock_class_once():
    forms = fast_forms()
    assert [f.name for f in forms] == FORM_NAMES  # a new entry needs its cases in these tests
    assert len({f.stock for f in forms}) == len(forms) and all(isinstance(f.stock, type) for f in forms)
    assert all(f.fast is not f.stock for f in forms)


@pytest.mark.parametrize("batch", [1, 3, 8])
@pytest.mark.parametrize("name", FORM_NAMES)
def test_each_fast_form_equals_its_stock_module_and_falls_back_under_autograd(name, batch):
    form = next(f for f in fast_forms() if f.name == name)
    torch.manual_seed(batch)
    stock, shape = _stock_module(name)
    stock.eval()
    fast = form.apply(copy.deepcopy(stock))
    assert type(stock) is form.stock and type(fast) is not form.stock and form.fits(stock)
    assert {k: v.shape for k, v in fast.state_dict().items()} == {k: v.shape for k, v in stock.state_dict().items()}
    for key, value in stock.state_dict().items():
        assert torch.equal(fast.state_dict()[key], value)
    x = 4 * torch.randn(batch, *shape)
    with torch.no_grad():
        torch.testing.assert_close(_output(fast, x), _output(stock, x), rtol=1e-5, atol=1e-5)
    # autograd records: the stock computation itself, gradients included
    grads = []
    for module in (fast, stock):
        leaf = x.clone().requires_grad_(True)
        out = _output(module, leaf)
        out.sum().backward()
        grads.append((out.detach(), leaf.grad))
    torch.testing.assert_close(grads[0], grads[1], rtol=1e-6, atol=1e-6)
    if name == "fused_qkv":  # a mask: the stock forward too
        mask = torch.zeros(batch, 1, shape[0], shape[0])
        mask[..., -3:] = torch.finfo(torch.float32).min
        with torch.no_grad():
            torch.testing.assert_close(
                _output(fast, x, attention_mask=mask), _output(stock, x, attention_mask=mask), rtol=1e-6, atol=1e-6
            )


@pytest.mark.parametrize("family", list(FAMILY_FORMS))
def test_a_sped_up_backbone_gives_the_same_features_and_keeps_its_weights(tiny_backbones, family):
    plain, fast = load_backbone(tiny_backbones[family]), load_backbone(tiny_backbones[family])
    counts = speed_up_backbone(fast)
    assert {name for name, count in counts.items() if count} == FAMILY_FORMS[family]
    assert counts["patch_conv"] == (family != "siglip2")  # one patch embedding where it is a Conv2d
    assert speed_up_backbone(fast) == dict.fromkeys(counts, 0)  # idempotent
    for form in fast_forms():  # nothing left in its stock class where the form fits
        root = fast.model.vision_model if form.vision_only else fast.model
        assert not [m for m in root.modules() if type(m) is form.stock and form.fits(m)]
    if family == "siglip":  # fused_qkv is for the vision tower only: the text tower keeps transformers' attention
        stock_attention = next(f.stock for f in fast_forms() if f.name == "fused_qkv")
        assert {type(layer.self_attn) for layer in fast.model.text_model.encoder.layers} == {stock_attention}
    assert list(fast.model.state_dict()) == list(plain.model.state_dict())
    assert fast.weights_hash() == plain.weights_hash() and fast.fingerprint() == plain.fingerprint()
    for count in (1, 5):
        images = torch.from_numpy(_images(count))
        (patches, pooled_features), (ref_patches, ref_pooled) = fast.encode_images(images), plain.encode_images(images)
        torch.testing.assert_close(patches, ref_patches, rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(pooled_features, ref_pooled, rtol=1e-5, atol=1e-5)
    for size in (64, 32, 24):  # larger than, equal to and smaller than the backbone's 32^2: bit for bit
        frames = _images(3, size)
        fast_pixels = pixel_values(fast, frames)
        assert (fast_pixels is None) == (family != "siglip")  # CLIP's processor crops, SigLIP2 patchifies: their own
        if fast_pixels is not None:
            assert torch.equal(fast_pixels, fast.preprocess_images(frames)["pixel_values"])
    for pooled in (True, False):
        ours = encode_images(fast, images, pooled=pooled)
        assert torch.equal(ours[0], patches)
        if pooled or family != "siglip":  # the MAP head is skipped for SigLIP only
            assert torch.equal(ours[1], pooled_features)
        else:
            assert ours[1] is None


def test_fast_backbone_false_leaves_transformers_modules_as_they_are_and_acts_the_same(policy_checkpoints):
    fast_classes = {form.fast for form in fast_forms()}
    stock = load_agent(str(policy_checkpoints["lclaa"]), fast_backbone=False)
    fast = load_agent(str(policy_checkpoints["lclaa"]))
    assert not {type(m) for m in stock.policy.backbone.model.modules()} & fast_classes
    assert {type(m) for m in fast.policy.backbone.model.modules()} & fast_classes
    for count in (1, 4):
        prompts = ["go to the green sofa", "find the black tv"] * 2
        obs = Observation(images=_images(count), prompts=prompts[:count], states=np.zeros((count, 159), np.float32))
        np.testing.assert_allclose(fast.act(obs), stock.act(obs), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("policy_type", POLICY_TYPES)
def test_policy_agent_acts_as_the_training_time_forward_pass(tiny_backbones, policy_type):
    """PolicyAgent (rewritten backbone, LCLAA's fused patch attention, no MAP head where unread) against the same
    weights in training mode over an untouched backbone: the same actions at batch 1 and 6, to float rounding."""
    from lerobot.configs import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class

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
