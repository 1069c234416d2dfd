"""Backbones: tiny checkpoints of every family saved with save_pretrained and loaded back by path."""

import shutil
import socket
import subprocess
import sys

import numpy as np
import pytest
import torch

from models.backbones import BackboneError, load_backbone, save_tiny_backbone

# variant -> (family, tokenizer format): model_type siglip is checked with SigLIP's sentencepiece
# tokenizer, a fast BPE one, and Gemma's special tokens (SigLIP2 fixed resolution).
VARIANTS = {
    "siglip": ("siglip", "bpe"),
    "siglip-sentencepiece": ("siglip", "sentencepiece"),
    "siglip2-fixed": ("siglip", "gemma"),
    "siglip2": ("siglip2", "bpe"),
    "clip": ("clip", "bpe"),
}
FAMILIES = tuple(VARIANTS)
PROMPTS = ["go to the red armchair", "find the tall shelf on the left", "navigate to the plant"]


@pytest.fixture(scope="module")
def tiny_dirs(tmp_path_factory):
    root = tmp_path_factory.mktemp("backbones")
    return {
        variant: save_tiny_backbone(root / variant, family, tokenizer=tokenizer)
        for variant, (family, tokenizer) in VARIANTS.items()
    }


@pytest.fixture(scope="module")
def backbones(tiny_dirs):
    return {family: load_backbone(path) for family, path in tiny_dirs.items()}


def native_images(batch: int = 2, size: int = 32, seed: int = 0) -> torch.Tensor:
    """uint8 HWC images at the tiny backbones' own resolution (no resize: only the pixel format differs)."""
    rng = np.random.default_rng(seed)
    return torch.from_numpy(rng.integers(0, 256, (batch, size, size, 3), dtype=np.uint8))


@pytest.mark.parametrize("family", FAMILIES)
def test_loaded_backbone_is_frozen(backbones, family):
    backbone = backbones[family]
    assert backbone.family == VARIANTS[family][0]
    assert not backbone.model.training
    assert not any(p.requires_grad for p in backbone.model.parameters())
    backbone.train()  # a parent module's train() leaves a frozen backbone in eval mode
    assert not backbone.training and not backbone.model.training
    patches, pooled = backbone.encode_images(native_images())
    text, text_pooled = backbone.encode_text(PROMPTS)
    assert not any(t.requires_grad for t in (patches, pooled, text, text_pooled))


def test_a_policy_holding_a_backbone_never_saves_or_optimises_its_weights(tiny_dirs):
    class Policy(torch.nn.Module):
        def __init__(self, backbone):
            super().__init__()
            self.backbone = backbone
            self.head = torch.nn.Linear(backbone.dims.embed_dim, 2)

    backbone = load_backbone(tiny_dirs["siglip"])
    policy = Policy(backbone)
    assert set(policy.state_dict()) == {"head.weight", "head.bias"}
    assert [p.shape for p in policy.parameters()] == [p.shape for p in policy.head.parameters()]
    policy.train()
    assert not backbone.model.training
    policy.to(torch.float64)  # .to() of the holder reaches the backbone's hidden model
    assert backbone.dtype == torch.float64
    patches, pooled = backbone.encode_images(native_images(1))
    assert patches.dtype == torch.float64
    policy.load_state_dict(policy.state_dict())  # strict: nothing of the backbone expected


@pytest.mark.parametrize("family", FAMILIES)
def test_output_shapes_match_dims(backbones, family):
    backbone = backbones[family]
    dims = backbone.dims
    patches, pooled = backbone.encode_images(torch.rand(3, 3, 64, 48))
    text, text_pooled = backbone.encode_text(PROMPTS[:2])
    assert patches.shape == (3, dims.num_patches, dims.image_dim)
    assert pooled.shape == (3, dims.embed_dim)
    assert text.shape == (2, dims.text_dim)
    assert text_pooled.shape == (2, dims.embed_dim)


@pytest.mark.parametrize("family", FAMILIES)
def test_text_T_is_pooled_state_before_projection_and_pooled_is_get_text_features(backbones, family):
    backbone = backbones[family]
    model = backbone.model
    tokens = backbone.tokenize(PROMPTS)
    text, text_pooled = backbone.encode_text(PROMPTS)
    with torch.no_grad():
        hidden = model.text_model(**tokens)
        features = model.get_text_features(**tokens).pooler_output
        if backbone.family == "clip":
            expected_T, projection = hidden.pooler_output, model.text_projection  # EOS state
        else:
            expected_T, projection = hidden.last_hidden_state[:, -1, :], model.text_model.head  # last token
        torch.testing.assert_close(text, expected_T)
        torch.testing.assert_close(text_pooled, features)
        torch.testing.assert_close(text_pooled, projection(text))


@pytest.mark.parametrize("family", FAMILIES)
def test_patches_are_vision_last_hidden_state_and_pooled_is_get_image_features(backbones, family):
    backbone = backbones[family]
    model = backbone.model
    images = native_images(3)
    pixels = backbone.preprocess_images(images)
    patches, pooled = backbone.encode_images(images)
    with torch.no_grad():
        hidden = model.vision_model(**pixels).last_hidden_state
        features = model.get_image_features(**pixels).pooler_output
        if backbone.family == "clip":
            assert hidden.shape[1] == patches.shape[1] + 1  # CLS at index 0 is left out of the patches
            hidden = hidden[:, 1:]
        torch.testing.assert_close(patches, hidden)
        torch.testing.assert_close(pooled, features)


@pytest.mark.parametrize("family", FAMILIES)
def test_float_chw_and_uint8_hwc_images_give_the_same_features(backbones, family):
    backbone = backbones[family]
    uint8_hwc = native_images()
    float_chw = uint8_hwc.permute(0, 3, 1, 2).float() / 255.0
    from_env, _ = backbone.encode_images(uint8_hwc.numpy())
    from_lerobot, _ = backbone.encode_images(float_chw)
    single, _ = backbone.encode_images(uint8_hwc[0])
    torch.testing.assert_close(from_lerobot, from_env, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(single[0], from_env[0], atol=1e-4, rtol=1e-4)


def test_naflex_pads_a_non_square_image_with_zero_tokens(backbones):
    backbone = backbones["siglip2"]
    pixels = backbone.preprocess_images(torch.rand(1, 3, 64, 32))  # aspect 2:1 -> fewer than max_num_patches
    valid = int(pixels["pixel_attention_mask"][0].sum())
    assert 0 < valid < backbone.dims.num_patches
    patches, _ = backbone.encode_images(torch.rand(1, 3, 64, 32))
    assert patches.shape[1] == backbone.dims.num_patches
    assert patches[0, valid:].abs().max() == 0 and patches[0, :valid].abs().amax(-1).min() > 0


def test_siglip_sentencepiece_checkpoint_loads_with_siglip_tokenizer(backbones, tiny_dirs):
    assert (tiny_dirs["siglip-sentencepiece"] / "spiece.model").is_file()
    assert type(backbones["siglip-sentencepiece"].tokenizer).__name__ == "SiglipTokenizer"
    tokens = backbones["siglip-sentencepiece"].tokenize(PROMPTS)["input_ids"]
    assert tokens.shape == (3, 16)  # SigLIP pads every prompt to max_position_embeddings


def test_siglip2_fixed_resolution_tokens_start_with_bos_and_end_with_eos(backbones):
    backbone = backbones["siglip2-fixed"]
    tokens = backbone.tokenize(PROMPTS[:1])
    ids = tokens["input_ids"][0][tokens["attention_mask"][0].bool()].tolist()
    assert ids[0] == backbone.tokenizer.bos_token_id and ids[-1] == backbone.tokenizer.eos_token_id


def test_float_input_is_not_rescaled_twice(backbones):
    backbone = backbones["siglip"]
    pixels = backbone.preprocess_images(torch.rand(2, 3, 32, 32))["pixel_values"]
    # SigLIP normalises [0, 1] to [-1, 1]; a second 1/255 would squeeze everything to about -1.
    assert pixels.min() < -0.9 and pixels.max() > 0.9


def test_float_images_outside_unit_range_are_refused(backbones):
    with pytest.raises(BackboneError, match=r"images: float images must be in \[0, 1\].*found max 255"):
        backbones["siglip"].encode_images(torch.full((1, 3, 32, 32), 255.0))


def test_images_with_wrong_channel_count_are_refused(backbones):
    with pytest.raises(BackboneError, match=r"images: expected 3 colour channels.*\(1, 4, 32, 32\)"):
        backbones["siglip"].encode_images(torch.rand(1, 4, 32, 32))


@pytest.mark.parametrize("family", FAMILIES)
def test_a_prompt_encodes_the_same_alone_or_in_a_batch(backbones, family):
    backbone = backbones[family]
    batch, _ = backbone.encode_text(PROMPTS)
    alone, _ = backbone.encode_text(PROMPTS[1:2])
    torch.testing.assert_close(alone[0], batch[1], atol=1e-5, rtol=1e-5)


def test_weights_hash_is_stable_across_loads_and_changes_with_the_weights(tiny_dirs, backbones, tmp_path):
    again = load_backbone(tiny_dirs["siglip"])
    assert again.weights_hash() == backbones["siglip"].weights_hash()
    assert len(again.weights_hash()) == 64
    other = load_backbone(save_tiny_backbone(tmp_path / "other", "siglip", seed=1))
    assert other.weights_hash() != again.weights_hash()


def test_family_is_checked_against_the_config(tiny_dirs):
    with pytest.raises(BackboneError, match=r"config.json: model_type is 'siglip', expected 'clip'"):
        load_backbone(tiny_dirs["siglip"], family="clip")
    with pytest.raises(BackboneError, match=r"family: unknown backbone family 'vit'"):
        load_backbone(tiny_dirs["siglip"], family="vit")
    with pytest.raises(BackboneError, match=r"family: unknown backbone family 'vit'"):
        save_tiny_backbone("/nonexistent", "vit")
    with pytest.raises(BackboneError, match=r"tokenizer: expected 'bpe' .*found 'sentencepiece' for family 'clip'"):
        save_tiny_backbone("/nonexistent", "clip", tokenizer="sentencepiece")


def test_unsupported_model_type_names_the_config(tiny_dirs, tmp_path):
    directory = shutil.copytree(tiny_dirs["siglip"], tmp_path / "bert")
    config = (directory / "config.json").read_text().replace('"model_type": "siglip"', '"model_type": "bert"', 1)
    (directory / "config.json").write_text(config)
    with pytest.raises(BackboneError) as err:
        load_backbone(directory)
    message = str(err.value)
    assert "\n" not in message
    assert f"{directory / 'config.json'}: field 'model_type' is 'bert'" in message
    assert "['clip', 'siglip', 'siglip2']" in message


@pytest.mark.parametrize(
    "missing, expected",
    [
        (("config.json",), "missing config.json"),
        (("tokenizer.json", "tokenizer_config.json"), "missing tokenizer"),
        (("preprocessor_config.json",), "missing image processor config"),
        (("model.safetensors",), "no \\*.safetensors weights"),
    ],
)
def test_incomplete_directory_names_the_path_and_the_missing_part(tiny_dirs, tmp_path, missing, expected):
    directory = shutil.copytree(tiny_dirs["clip"], tmp_path / "partial")
    for name in missing:
        (directory / name).unlink()
    with pytest.raises(BackboneError, match=f"^{directory}: {expected}") as err:
        load_backbone(directory)
    assert "\n" not in str(err.value)


def test_a_name_shipped_in_the_checkpoints_folder_loads_by_name(tiny_dirs, backbones, tmp_path, monkeypatch):
    from models.backbones import loading

    shutil.copytree(tiny_dirs["siglip"], tmp_path / "lcla-tiny")
    monkeypatch.setattr(loading, "EMBEDDED_DIR", tmp_path)
    backbone = load_backbone("lcla-tiny")
    assert backbone.name_or_path == "lcla-tiny"
    assert backbone.weights_hash() == backbones["siglip"].weights_hash()


def test_missing_directory_and_file_paths_are_named(tmp_path):
    with pytest.raises(BackboneError, match=f"^{tmp_path / 'nope'}: no such directory"):
        load_backbone(tmp_path / "nope")
    (tmp_path / "weights.bin").write_bytes(b"")
    with pytest.raises(BackboneError, match="weights.bin: is a file; expected a backbone directory"):
        load_backbone(tmp_path / "weights.bin")


@pytest.fixture
def no_network(monkeypatch):
    attempts = []

    def refuse(self, address, *args):
        attempts.append(address)
        raise OSError(f"network blocked by the test: connect to {address}")

    monkeypatch.setattr(socket.socket, "connect", refuse)
    monkeypatch.setattr(socket.socket, "connect_ex", refuse)
    return attempts


@pytest.fixture
def hf_home(monkeypatch, tmp_path):
    """An empty Hugging Face home for this test, offline unless the test says otherwise."""
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    monkeypatch.delenv("HF_HUB_CACHE", raising=False)
    return tmp_path / "hf"


def test_offline_missing_id_fails_fast_with_a_hint_and_no_network(no_network, hf_home):
    with pytest.raises(BackboneError) as err:
        load_backbone("google/siglip2-base-patch16-224")
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith("google/siglip2-base-patch16-224: not on disk and HF_HUB_OFFLINE=1")
    assert "local snapshot directory" in message and "HF_HOME" in message
    assert no_network == []


def test_online_without_network_is_one_line_with_the_same_hint(no_network, hf_home, monkeypatch):
    from huggingface_hub import constants

    def no_dns(*args, **kwargs):
        no_network.append(args[:2])
        raise socket.gaierror(-2, "Name or service not known (blocked by the test)")

    monkeypatch.setattr(socket, "getaddrinfo", no_dns)
    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", False)
    monkeypatch.setenv("HF_HUB_OFFLINE", "0")
    with pytest.raises(BackboneError) as err:
        load_backbone("google/siglip-base-patch16-224")
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith("google/siglip-base-patch16-224: could not download it from the Hugging Face Hub")
    assert message.endswith("pass the path of a local snapshot directory, or set HF_HOME to a cache that holds it")


def test_offline_id_loads_from_the_hf_home_cache(no_network, hf_home, tiny_dirs, backbones):
    """A Hub id found in HF_HOME's cache (the layout huggingface_hub writes) loads offline, same weights."""
    revision = "0" * 40
    repo = hf_home / "hub" / "models--google--siglip2-base-patch16-224"
    shutil.copytree(tiny_dirs["siglip"], repo / "snapshots" / revision)
    (repo / "refs").mkdir()
    (repo / "refs" / "main").write_text(revision)
    backbone = load_backbone("google/siglip2-base-patch16-224")
    assert backbone.name_or_path == "google/siglip2-base-patch16-224"
    assert backbone.weights_hash() == backbones["siglip"].weights_hash()
    assert no_network == []


def test_package_import_is_light():
    code = (
        "import sys, models.backbones as b; heavy = [m for m in ('torch', 'transformers', 'lerobot') "
        "if m in sys.modules]; assert not heavy, heavy; assert callable(b.load_backbone)"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


# --- the checkpoint's own text preprocessing (SigLIP2: lower-cased, padded on the right to max_length)
def test_siglip2_fixed_resolution_is_identified_by_its_gemma_tokenizer(backbones):
    backbone = backbones["siglip2-fixed"]
    assert type(backbone.tokenizer).__name__ == "GemmaTokenizer"
    assert (backbone.family, backbone.identity) == ("siglip", "siglip2")  # loads as siglip, is SigLIP2
    assert backbone.label == "SigLIP2 (siglip2-fixed)"
    assert (backbones["siglip"].identity, backbones["siglip"].label) == ("siglip", "SigLIP (siglip)")
    assert backbones["siglip2"].identity == "siglip2" and backbones["clip"].label == "CLIP (clip)"


def test_a_siglip_checkpoint_named_siglip2_is_siglip2(tiny_dirs, tmp_path):
    directory = shutil.copytree(tiny_dirs["siglip"], tmp_path / "siglip2-base-patch16-224")
    assert load_backbone(directory).identity == "siglip2"


def test_siglip2_prompts_are_lower_cased_as_in_its_training(backbones):
    backbone = backbones["siglip2-fixed"]
    capitalised = backbone.tokenize(["Go to the Red armchair"])
    lower = backbone.tokenize(["go to the red armchair"])
    assert backbone.tokenizer.unk_token_id not in capitalised["input_ids"][0].tolist()
    torch.testing.assert_close(capitalised["input_ids"], lower["input_ids"])


@pytest.mark.parametrize("variant", ["siglip2-fixed", "siglip", "siglip-sentencepiece", "siglip2"])
def test_siglip_family_pads_on_the_right_to_max_length(backbones, variant):
    backbone = backbones[variant]
    tokens = backbone.tokenize(["go to the plant"])
    mask = tokens["attention_mask"][0].tolist()
    assert len(mask) == backbone.model.config.text_config.max_position_embeddings
    assert mask[0] == 1 and mask[-1] == 0 and mask == sorted(mask, reverse=True)  # text first, then padding


def test_the_policies_tokenizer_step_tokenizes_as_the_backbone_and_reloads(backbones, tiny_dirs, tmp_path):
    from lerobot.processor import PolicyProcessorPipeline

    from models.backbones import tokenizer_step_settings
    from models.policies.common.processor_common import BackboneTokenizerStep

    for variant in ("siglip2-fixed", "siglip", "clip"):
        settings = tokenizer_step_settings(tiny_dirs[variant])
        assert settings["padding_side"] == "right" and settings["lowercase"] == (variant == "siglip2-fixed")
        step = BackboneTokenizerStep(**settings)
        prompts = ["Go to the Red armchair.", "find the tall shelf"]
        ours, theirs = step._tokenize_text(prompts), backbones[variant].tokenize(prompts)
        torch.testing.assert_close(ours["input_ids"], theirs["input_ids"])
        torch.testing.assert_close(ours["attention_mask"], theirs["attention_mask"])
    PolicyProcessorPipeline(steps=[step], name="pre").save_pretrained(tmp_path)
    (loaded,) = PolicyProcessorPipeline.from_pretrained(tmp_path, config_filename="pre.json").steps
    assert isinstance(loaded, BackboneTokenizerStep) and loaded.lowercase == step.lowercase
