"""One expert hash (issue 8): a recorded dataset names the expert that recorded it, the policies' frozen head
hashes it with the same function, and a dataset's latents refuse another expert in one line."""

import json

import pytest

from lcla_data import schema
from lcla_data.dataset import DatasetError, check_dataset_expert
from models.policies.common.frozen import ExpertHead
from recorders.expert import FrozenExpert, load_expert

TINY_EXPERT_SEED = 0  # tests/conftest.py records shared_dataset with FrozenExpert.random(0)


def test_dataset_meta_names_the_recording_expert_by_its_hash(shared_dataset):
    meta = json.loads((shared_dataset / schema.ROOM_META).read_text())
    assert meta["expert"]["weights_hash"] == FrozenExpert.random(seed=TINY_EXPERT_SEED).weights_hash()
    check_dataset_expert(shared_dataset, meta["expert"]["weights_hash"])  # the same expert passes


def test_latents_against_another_expert_fail_naming_the_field(shared_dataset):
    other = FrozenExpert.random(seed=TINY_EXPERT_SEED + 1).weights_hash()
    with pytest.raises(
        DatasetError,
        match=r"lcla_room\.json: field 'expert\.weights_hash' is [0-9a-f]{16}\.\.\., "
        r"but the policy's expert has",
    ) as err:
        check_dataset_expert(shared_dataset, other, "the policy's expert")
    assert "\n" not in str(err.value)


def test_policy_head_and_dataset_use_one_hash_function():
    expert = load_expert()
    assert ExpertHead(expert, 256).weights_hash() == expert.weights_hash()
    assert FrozenExpert.random(seed=0).weights_hash() != FrozenExpert.random(seed=1).weights_hash()
    assert load_expert().weights_hash() == expert.weights_hash()  # stable across loads
