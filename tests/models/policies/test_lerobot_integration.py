"""The lcla policies inside lerobot's own machinery: ``make_policy`` from a recorded dataset's metadata,
``lerobot-train`` for two steps per type through the plugin shim, and ``lerobot-eval``'s loading path."""

from __future__ import annotations

import importlib.metadata
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from policy_helpers import POLICY_TYPES, tiny_policy_config, tiny_policy_flags

from lcla_data import schema

REPO = Path(__file__).resolve().parents[3]


def lerobot_train() -> str:
    exe = shutil.which("lerobot-train", path=str(Path(sys.executable).parent))
    assert exe, "lerobot-train is not installed in this venv"
    return exe


@pytest.mark.parametrize("policy_type", POLICY_TYPES)
def test_make_policy_builds_each_type_from_a_recorded_datasets_metadata(backbone_dir, policy_dataset, policy_type):
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
    from lerobot.policies.factory import make_policy

    meta = LeRobotDatasetMetadata("local/policy", root=policy_dataset)
    policy = make_policy(tiny_policy_config(policy_type, backbone_dir), ds_meta=meta)
    assert policy.name == policy_type
    assert schema.image_key() in policy.config.input_features
    assert list(policy.config.output_features) == [schema.ACTION]


@pytest.mark.slow
@pytest.mark.parametrize("policy_type", POLICY_TYPES)
def test_lerobot_train_runs_two_steps_through_the_plugin_shim(backbone_dir, policy_dataset, tmp_path, policy_type):
    names = {d.metadata.get("Name") for d in importlib.metadata.distributions()}
    assert "lerobot_policy_lcla" in names, "the plugin shim is not installed: run `make install`"
    out = tmp_path / "train"
    cmd = [
        lerobot_train(),
        f"--policy.type={policy_type}",
        f"--policy.backbone={backbone_dir}",
        *tiny_policy_flags(policy_type),
        f"--dataset.root={policy_dataset}",
        "--dataset.repo_id=local/x",
        "--policy.push_to_hub=false",
        "--steps=2",
        "--batch_size=4",
        "--num_workers=0",
        "--save_freq=2",
        "--log_freq=1",
        "--wandb.enable=false",
        f"--output_dir={out}",
    ]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    result = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "step:2 " in result.stderr + result.stdout
    saved = out / "checkpoints" / "last" / "pretrained_model"
    config = json.loads((saved / "config.json").read_text())
    assert config["type"] == policy_type and config["backbone_hash"]


def test_lerobot_eval_loading_path_acts_on_a_real_observation(backbone_dir, policy_dataset, frame_batch, tmp_path):
    """What lerobot-eval does with ``--policy.path``: config from the directory, ``make_policy`` (which
    calls ``from_pretrained``), the saved processors, then ``select_action`` on one observation."""
    from lerobot.configs import PreTrainedConfig
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
    from lerobot.policies.factory import get_policy_class, make_policy, make_pre_post_processors

    meta = LeRobotDatasetMetadata("local/policy", root=policy_dataset)
    trained = make_policy(tiny_policy_config("lclaa", backbone_dir), ds_meta=meta)
    pre, post = make_pre_post_processors(trained.config, dataset_stats=meta.stats)
    trained.save_pretrained(tmp_path)
    pre.save_pretrained(tmp_path)
    post.save_pretrained(tmp_path)

    cfg = PreTrainedConfig.from_pretrained(tmp_path)
    cfg.pretrained_path = tmp_path
    policy = make_policy(cfg, ds_meta=meta)
    assert isinstance(policy, get_policy_class("lclaa")) and not policy.training
    pre, post = make_pre_post_processors(cfg, pretrained_path=str(tmp_path))
    observation = {
        schema.image_key(): frame_batch[schema.image_key()][0],  # one unbatched frame
        schema.STATE: frame_batch[schema.STATE][0],
        "task": frame_batch["task"][0],
    }
    action = post(policy.select_action(pre(observation)))
    assert action.shape == (1, 2) and action.abs().max() <= 1.0
    with torch.no_grad():
        direct = trained.eval().select_action(
            {schema.image_key(): frame_batch[schema.image_key()][:1], "task": frame_batch["task"][:1]}
        )
    torch.testing.assert_close(action, direct)


@pytest.mark.parametrize("family", ["siglip", "clip"])
def test_the_task_reaches_the_policy_through_lerobots_tokenizer_step(
    backbone_dirs, policy_dataset, frame_batch, family
):
    """The pre-processor holds lerobot's ``TokenizerProcessorStep`` loaded by path from the backbone's
    snapshot; the tokens it writes give the same T and the same actions as the backbone's own tokenizer."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from lerobot.processor import TokenizerProcessorStep
    from lerobot.utils.constants import OBS_LANGUAGE_TOKENS

    meta = LeRobotDatasetMetadata("local/policy", root=policy_dataset)
    policy = make_policy(tiny_policy_config("lclaa", backbone_dirs[family]), ds_meta=meta).eval()
    pre, _ = make_pre_post_processors(policy.config, dataset_stats=meta.stats)
    steps = [s for s in pre.steps if isinstance(s, TokenizerProcessorStep)]
    assert len(steps) == 1 and Path(steps[0].tokenizer_name) == Path(backbone_dirs[family])

    batch = pre({schema.image_key(): frame_batch[schema.image_key()][:3], "task": frame_batch["task"][:3]})
    assert batch[OBS_LANGUAGE_TOKENS].shape[0] == 3
    from_tokens = policy.batch_features(batch, schema.image_key())["text"]
    policy._text_memo.clear()
    from_strings = policy.encode_text(frame_batch["task"][:3])[0]
    torch.testing.assert_close(from_tokens, from_strings)
    with torch.no_grad():
        direct = policy.select_action(
            {schema.image_key(): frame_batch[schema.image_key()][:3], "task": frame_batch["task"][:3]}
        )
        policy._text_memo.clear()
        torch.testing.assert_close(policy.select_action(batch), direct)
