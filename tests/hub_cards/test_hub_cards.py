"""``hub_cards``: cards filled from the artefacts validate with huggingface_hub's card classes, carry the
artefacts' numbers, the shipped cards are current, and ``--push_to_hub`` fails at once offline."""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from lcla_data import schema

REPO = Path(__file__).resolve().parents[2]
SHIPPED_BACKBONES = REPO / "models" / "backbones" / "checkpoints"


@pytest.fixture(scope="module")
def card(shared_dataset):
    from huggingface_hub import DatasetCard

    from hub_cards.dataset import dataset_card

    return DatasetCard(dataset_card(shared_dataset).content)  # parsed back: the YAML must load as card data


def test_dataset_card_metadata_is_lerobots_layout(card):
    data = card.data.to_dict()
    assert data["license"] == "apache-2.0" and data["task_categories"] == ["robotics"]
    assert "LeRobot" in data["tags"] and "room_a" in data["tags"]
    assert data["configs"] == [{"config_name": "default", "data_files": "data/*/*.parquet"}]


def test_dataset_card_carries_the_numbers_of_its_meta(card, shared_dataset):
    from lcla_data.dataset import read_info, read_meta

    info = read_info(shared_dataset)
    text = card.text
    assert f"{info['total_episodes']} / {info['total_frames']} / {info['fps']}" in text
    for key, feature in info["features"].items():
        assert f"| `{key}` | {feature['dtype']} | {'x'.join(map(str, feature['shape']))} |" in text
    prompts = read_meta(shared_dataset, schema.PROMPTS_META)
    for goal, spec in prompts["goals"].items():
        for p in spec["prompts"]:
            assert f"| {goal} | {p['kind']} | {p['text']} |" in text
    stats = json.loads((shared_dataset / "meta" / "stats.json").read_text())
    assert ", ".join(f"{v:.3f}" for v in stats["action"]["mean"]) in text
    assert f"start mode `{read_meta(shared_dataset, schema.ROOM_META)['recording']['env']['start']}`" in text


def test_dataset_card_names_the_hash_a_policy_records_for_its_expert(card, shared_dataset):
    from lcla_data.dataset import read_meta
    from models.policies.common.frozen import ExpertHead
    from recorders.expert import FrozenExpert

    seed = read_meta(shared_dataset, schema.ROOM_META)["recording"]["random_expert_seed"]
    assert ExpertHead(FrozenExpert.random(seed=seed), 256).weights_hash() in card.text


def test_dataset_cards_record_command_parses_back_to_the_recorded_settings(card, shared_dataset):
    from lcla_data.cli import parse_config
    from lcla_data.dataset import read_meta
    from recorders.record import PLAN_FIELDS, RecordConfig, _plan

    command = card.text.split("```bash\n", 1)[1].split("\n```", 1)[0]
    argv = shlex.split(command)
    assert argv[0] == "lcla-record"
    recorded = read_meta(shared_dataset, schema.ROOM_META)["recording"]
    cfg = parse_config("record", RecordConfig, argv[1:])
    assert _plan(cfg) == {k: recorded[k] for k in PLAN_FIELDS}
    assert cfg.num_frames == recorded["num_frames"]


def test_shipped_cards_are_current():
    """Regenerate every shipped card; a stale one fails (run ``lcla-card expert`` / ``lcla-card backbone``)."""
    from hub_cards.expert import expert_card
    from hub_cards.models import backbone_card
    from recorders.expert import DEFAULT_CHECKPOINT

    experts = sorted(d for d in Path(DEFAULT_CHECKPOINT).parent.iterdir() if (d / "config.json").is_file())
    assert Path(DEFAULT_CHECKPOINT) in experts and len(experts) >= 2  # the default and expert v1 (room_a) at least
    shipped = [(d, expert_card) for d in experts]
    shipped += [(d, backbone_card) for d in sorted(SHIPPED_BACKBONES.glob("*")) if (d / "config.json").is_file()]
    for directory, make in shipped:
        assert (directory / "README.md").read_text() == make(directory).content, (
            f"{directory}/README.md is stale: regenerate it with lcla-card"
        )
        summary = directory / "training_summary.json"
        if summary.is_file():  # a pretrained backbone's card carries its pretraining numbers
            steps = json.loads(summary.read_text())["steps"]
            assert f"| steps | {steps} |" in (directory / "README.md").read_text()


def test_expert_card_model_index_holds_its_evaluation():
    from huggingface_hub import ModelCard

    from hub_cards.expert import expert_card
    from recorders.expert import DEFAULT_CHECKPOINT

    config = json.loads((Path(DEFAULT_CHECKPOINT) / "config.json").read_text())
    parsed = ModelCard(expert_card(DEFAULT_CHECKPOINT).content)
    found = {(r.dataset_type, r.metric_type): r.metric_value for r in parsed.data.eval_results}
    for room, ev in config["evaluation"].items():
        for metric in ("success_rate", "spl", "collision_rate"):
            assert found[(f"lcla/{room}", metric)] == pytest.approx(ev["overall"][metric])
    assert f"{config['num_parameters']:,} parameters" in parsed.text
    assert "evaluate or record it with `--env.physics v1 --env.clip_obstacle_features true" in parsed.text
    v1 = ModelCard(expert_card(Path(DEFAULT_CHECKPOINT).parent / "room_a").content)  # its world, from config.json
    assert (
        "evaluate or record it with `--env.physics v0 --env.clip_obstacle_features false --env.obstacle_order xy "
        in v1.text
    )


def test_backbone_card_counts_the_weights_and_warns_for_lcla_tiny(tmp_path):
    from huggingface_hub import ModelCard
    from safetensors.torch import load_file

    from hub_cards.models import backbone_card
    from models.backbones import save_tiny_backbone

    directory = save_tiny_backbone(tmp_path / "lcla-tiny")
    parsed = ModelCard(backbone_card(directory).content)
    count = sum(t.numel() for t in load_file(directory / "model.safetensors").values())
    assert f"{count:,} parameters" in parsed.text
    assert "not a web-scale VLM" in parsed.text and parsed.data.model_name == "lcla-tiny"
    other = save_tiny_backbone(tmp_path / "siglip-small")
    assert "not a web-scale VLM" not in backbone_card(other).content


def test_a_resumed_backbone_card_states_every_command_of_its_schedule():
    """A checkpoint trained to 20 steps then resumed to 40 is reproduced by both commands, not by one 40-step run."""
    from hub_cards.models import pretrain_commands

    config = {"steps": 40, "run_dir": "run", "model": {"hidden_size": 32}}
    assert pretrain_commands({"config": config}) == [
        "lcla-pretrain-backbone --steps=40 --run_dir=run --model.hidden_size=32"
    ]
    resumed = pretrain_commands(
        {"config": config, "schedule": [{"from_step": 0, "steps": 20}, {"from_step": 20, "steps": 40}]}
    )
    assert [c.split()[1] for c in resumed] == ["--steps=20", "--steps=40"]
    stopped = pretrain_commands(
        {"config": config, "schedule": [{"from_step": 0, "steps": 30}, {"from_step": 10, "steps": 40}]}
    )
    assert stopped[0].endswith("  # stopped at step 10") and "#" not in stopped[1]


def run_cli(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", *argv],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
        env={**__import__("os").environ, "HF_HUB_OFFLINE": "1"},
    )


@pytest.mark.parametrize(
    ("module", "verb", "args"),
    [
        ("hub_cards.cli", "card dataset", ["dataset", "--hub_repo_id=me/data"]),
        ("recorders.record", "record", ["--repo_id=me/data"]),
        ("models.train", "train", ["--hub_repo_id=me/policy"]),
    ],
)
def test_push_to_hub_offline_fails_in_one_line_before_any_work(module, verb, args, tmp_path):
    out = tmp_path / "out"
    where = {
        "hub_cards.cli": [f"--root={tmp_path / 'missing'}"],
        "recorders.record": [f"--root={out}"],
        "models.train": [f"--output_dir={out}", f"--dataset.root={tmp_path / 'missing'}"],
    }[module]
    result = run_cli(module, *args, *where, "--push_to_hub=true")
    assert result.returncode == 1
    assert result.stderr.strip().splitlines()[-1].startswith(f"lcla-{verb}: error: push_to_hub: HF_HUB_OFFLINE=1")
    assert not out.exists()  # nothing was recorded or trained (and the missing dataset was never read)


def test_lcla_card_writes_the_card_beside_the_dataset_copy(shared_dataset, tmp_path):
    import shutil

    root = tmp_path / "copy"
    shutil.copytree(shared_dataset, root)
    result = run_cli("hub_cards.cli", "dataset", f"--root={root}")
    assert result.returncode == 0, result.stderr
    assert (root / "README.md").read_text().startswith("---\n")


def test_lcla_card_without_a_kind_ends_with_one_line():
    result = run_cli("hub_cards.cli", "--root=x")
    assert result.returncode == 1
    assert (
        result.stderr.strip() == "lcla-card: error: expected a kind, one of ['dataset', 'expert', 'backbone', "
        "'policy'], first; found '--root=x'"
    )


def test_augmented_dataset_card_names_its_views_and_source(augmented):
    import shutil

    from huggingface_hub import DatasetCard

    from hub_cards import write_cards
    from lcla_data.dataset import read_meta

    root = augmented.parent / "aug_copy"
    shutil.copytree(augmented, root, dirs_exist_ok=True)
    (path,) = write_cards(datasets=[root])
    text = DatasetCard.load(path).text
    meta = read_meta(root, schema.AUGMENT_META)
    assert f"{meta['num_views']} augmented views per frame" in text and str(meta["source"]) in text
    for key in meta["view_keys"]:
        assert f"| `{key}` | video |" in text


def test_lcla_tiny_card_reproduces_its_pretraining_and_shows_the_probe():
    """The shipped lcla-tiny card's commands (one per ``--steps`` of its schedule: from scratch, then resumes)
    parse back to the checkpoint's own pretraining config, and its probe table holds probe.json's numbers."""
    from dataclasses import asdict

    from lcla_data.cli import parse_config
    from models.pretraining.pretrain import PretrainConfig

    directory = SHIPPED_BACKBONES / "lcla-tiny"
    text = (directory / "README.md").read_text()
    commands = [line.split("  #")[0] for line in text.splitlines() if line.startswith("lcla-pretrain-backbone ")]
    summary = json.loads((directory / "training_summary.json").read_text())
    schedule = summary.get("schedule") or [{"from_step": 0, "steps": summary["config"]["steps"]}]
    assert len(commands) == len(schedule)
    for command, segment in zip(commands, schedule, strict=True):
        cfg = parse_config("pretrain-backbone", PretrainConfig, command.split()[1:])
        assert json.loads(json.dumps(asdict(cfg), default=str)) == {**summary["config"], "steps": segment["steps"]}
    assert schedule[-1]["steps"] == summary["steps"] == summary["config"]["steps"]
    probe = json.loads((directory / "probe.json").read_text())
    for row in probe["rows"]:
        assert f"| {row['room']} | {row['light']} | {row['labels']} | {row['frames']} |" in text
        assert f"{row['top1']:.3f}" in text
