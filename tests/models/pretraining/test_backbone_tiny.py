"""lcla-tiny: its corpus (procedural rooms only, captions from the segmentation), tokenizer, pretraining
(loss falls, resumes), the shipped checkpoint and the probe."""

import csv
import json
import re
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from models.pretraining.architecture import TinyModelConfig, build_tokenizer, tokenizer_texts
from models.pretraining.corpus import CorpusConfig, build_corpus, load_corpus
from models.pretraining.pretrain import PretrainConfig, pretrain
from models.pretraining.views import VISIBLE_FRACTION, RoomViewer

REPO = Path(__file__).resolve().parents[3]
SHIPPED = REPO / "models" / "backbones" / "checkpoints" / "lcla-tiny"
TINY_MODEL = TinyModelConfig(
    image_size=32,
    patch_size=8,
    hidden_size=32,
    intermediate_size=64,
    num_heads=2,
    vision_layers=1,
    text_layers=1,
    max_length=24,
    vocab_size=400,
)


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    cfg = CorpusConfig(
        root=tmp_path_factory.mktemp("corpus"),
        first_seed=10_000,
        rooms=2,
        frames_per_room=10,
        image_size=32,
        render_size=96,
    )
    build_corpus(cfg)
    return cfg


DESCRIBED = re.compile(r"^an? (?P<noun>.+?) (?P<where>on the left|on the right|ahead) (nearby|in the distance)$")


def _nouns(record, caption):
    """The object nouns a caption names (description parts, label, prompt, 'the X is where')."""
    if caption.startswith(("an empty", "a bare")):
        return []
    if ", " in caption or DESCRIBED.match(caption):
        return [DESCRIBED.match(part)["noun"] for part in caption.split(", ")]
    for pattern in (
        r"^the (.+) is (on the left|on the right|ahead)$",
        r"^(?:go|navigate) to the (.+?)$",
        r"^find the (.+?)(?: in the room)?$",
    ):
        found = re.match(pattern, caption, flags=re.IGNORECASE)
        if found:
            return [found[1]]
    return [caption]  # the bare label


def test_corpus_captions_name_only_objects_its_segmentation_shows(corpus):
    from models.pretraining.views import Pose
    from recorders.sim.procedural import procedural_room

    _, records = load_corpus(corpus.root)
    checked = 0
    for room in sorted({r["room"] for r in records}):
        spec = procedural_room(int(room.split(":")[1]))
        with RoomViewer(spec, (corpus.render_size, corpus.render_size)) as viewer:
            for record in (r for r in records if r["room"] == room):
                viewer.pose(Pose(**record["pose"]))  # an independent render of the same pose
                seen = viewer.visible_objects(viewer.segmentation(), VISIBLE_FRACTION)
                nouns = {v.category for v in seen} | {f"{v.color} {v.category}" for v in seen}
                for caption in record["captions"]:
                    for noun in _nouns(record, caption):
                        assert noun.lower() in nouns, (caption, sorted(nouns))
                        checked += 1
    assert checked > 20


def test_a_corpus_view_is_the_envs_camera_frame_at_the_same_pose_light_and_camera_height():
    """The viewer sets its scene up with the env's own code (``recorders.sim.scene.Scene``): the same pixels."""
    import mujoco

    from models.pretraining.views import Pose
    from recorders.sim import LIGHT_LEVELS, make_env

    env = make_env("room_a", image_size=(48, 64), domain_randomization=False)
    env.reset(seed=0, options={"light_level": "low", "camera_height_offset": 0.2})
    env.scene.place_robot(1.0, -0.6, 0.7)
    mujoco.mj_forward(env.model, env.data)
    with RoomViewer(env.spec_room, (48, 64), env.config) as viewer:
        viewer.pose(Pose(1.0, -0.6, 0.7, camera_height_offset=0.2, light_scale=LIGHT_LEVELS["low"]))
        np.testing.assert_array_equal(viewer.render(), env.render())
    env.close()


def test_corpus_rooms_are_procedural_and_never_room_a_or_b(corpus):
    _, records = load_corpus(corpus.root)
    assert {r["room"] for r in records} == {"procedural:10000", "procedural:10001"}
    code = (
        "import json, sys; from pathlib import Path\n"
        "opened = []\n"
        "sys.addaudithook(lambda e, a: opened.append(str(a[0])) if e == 'open' else None)\n"
        "from models.pretraining.corpus import CorpusConfig, build_corpus\n"
        f"build_corpus(CorpusConfig(root=Path({str(corpus.root.parent / 'audit')!r}), first_seed=10002, rooms=1, "
        "frames_per_room=2, image_size=32, render_size=64))\n"
        "print(json.dumps([p for p in opened if p.endswith('.toml')]))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    opened = json.loads(out.stdout.strip().splitlines()[-1])
    assert any(p.endswith("catalogue.toml") for p in opened)  # the hook sees the generator's reads
    assert not [p for p in opened if "/rooms/" in p], opened


def test_an_interrupted_corpus_resumes_and_keeps_finished_shards(corpus, tmp_path):
    cfg = replace(corpus, root=tmp_path / "c", rooms=1, frames_per_room=2)
    build_corpus(cfg)
    first = (cfg.root / "shard_010000.npz").stat().st_mtime_ns
    build_corpus(replace(cfg, rooms=2))  # one more room; the first shard is not rewritten
    assert (cfg.root / "shard_010000.npz").stat().st_mtime_ns == first
    images, records = load_corpus(cfg.root)
    assert images.shape == (4, 32, 32, 3) and images.dtype == np.uint8 and len(records) == 4
    with pytest.raises(ValueError, match="corpus.json: corpus built with other settings"):
        build_corpus(replace(cfg, frames_per_room=3))


def test_tokenizer_round_trips_and_knows_the_catalogue_words(corpus, tmp_path):
    from transformers import AutoTokenizer

    from recorders.sim.catalogue import load_catalogue

    _, records = load_corpus(corpus.root)
    build_tokenizer(tokenizer_texts(records, [10_000]), TINY_MODEL).save_pretrained(tmp_path)
    tokenizer = AutoTokenizer.from_pretrained(tmp_path, local_files_only=True)
    for text in ("go to the white fridge", "find the orange bicycle next to the black piano"):
        ids = tokenizer(text)["input_ids"]
        assert tokenizer.unk_token_id not in ids
        assert tokenizer.decode(ids, skip_special_tokens=True) == text
    words = [c.name.replace("_", " ") for c in load_catalogue().categories]  # Room B's categories among them
    assert all(tokenizer.unk_token_id not in tokenizer(w)["input_ids"] for w in words)


def test_tokenizer_loads_in_lerobots_tokenizer_step(corpus, tmp_path):
    from lerobot.processor import TokenizerProcessorStep

    _, records = load_corpus(corpus.root)
    build_tokenizer(tokenizer_texts(records, [10_000]), TINY_MODEL).save_pretrained(tmp_path)
    step = TokenizerProcessorStep(tokenizer_name=str(tmp_path), max_length=24, padding="max_length")
    ids = step.input_tokenizer("Go to the white fridge")["input_ids"]
    assert step.input_tokenizer.unk_token_id not in ids and len(ids) > 2


def _read_log(run_dir):
    with open(run_dir / "train_log.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_pretraining_lowers_the_loss_resumes_and_writes_a_loadable_backbone(corpus, tmp_path):
    from models.backbones import load_backbone

    cfg = PretrainConfig(
        corpus=corpus,
        model=TINY_MODEL,
        output_dir=tmp_path / "model",
        run_dir=tmp_path / "run",
        steps=40,
        batch_size=8,
        lr=3e-3,
        warmup_steps=2,
        val_rooms=1,
        log_every=10,
        save_every=20,
    )
    pretrain(replace(cfg, steps=20))  # an "interrupted" run: stops at step 20 with its checkpoint
    assert json.loads((cfg.run_dir / "checkpoint" / "state.json").read_text())["step"] == 20
    pretrain(cfg)  # resumes at 20
    rows = _read_log(cfg.run_dir)
    assert [int(r["step"]) for r in rows] == [10, 20, 30, 40]
    # every caption naming a frame's label is a positive for it, so the loss falls less far than with one positive
    assert float(rows[-1]["loss"]) < 0.85 * float(rows[0]["loss"])
    assert all(0.0 <= float(r["val_top1"]) <= 1.0 for r in rows if r["val_top1"])
    assert (cfg.run_dir / "loss_curve.png").stat().st_size > 1000
    assert any((cfg.run_dir / "tensorboard").iterdir())
    backbone = load_backbone(cfg.output_dir)
    _, pooled = backbone.encode_text(["go to the red chair"])
    assert pooled.shape == (1, 32)
    summary = json.loads((cfg.output_dir / "training_summary.json").read_text())
    assert summary["steps"] == 40 and summary["final_train_loss"] < summary["first_train_loss"]
    # the run went to 20 under --steps=20, then resumed under --steps=40 (the cosine re-stretched at step 20)
    assert summary["schedule"] == [{"from_step": 0, "steps": 20}, {"from_step": 20, "steps": 40}]


def test_the_steps_schedule_records_a_resume_only_when_steps_change():
    from models.pretraining.schedule import extend_schedule

    assert extend_schedule({"step": 0}, 2400) == [{"from_step": 0, "steps": 2400}]
    interrupted = {"step": 1000, "schedule": [{"from_step": 0, "steps": 2400}]}
    assert extend_schedule(interrupted, 2400) == interrupted["schedule"]  # same --steps: one schedule
    # a checkpoint from before the history finished its own steps; a larger --steps is a warm restart there
    assert extend_schedule({"step": 2400}, 7200) == [
        {"from_step": 0, "steps": 2400},
        {"from_step": 2400, "steps": 7200},
    ]


def test_batches_hold_few_rooms_and_every_caption_naming_a_label_is_its_positive(corpus, tmp_path):
    from transformers import AutoTokenizer

    from models.pretraining.objective import LABEL_TEMPLATES, CaptionBank, draw_frames, frame_label

    _, records = load_corpus(corpus.root)
    build_tokenizer(tokenizer_texts(records, [10_000, 10_001]), TINY_MODEL).save_pretrained(tmp_path)
    tokenizer = AutoTokenizer.from_pretrained(tmp_path, local_files_only=True)
    bank = CaptionBank(records, tokenizer, TINY_MODEL.max_length, label_fraction=1.0)
    rooms = sorted({r["room"] for r in records})
    by_room = [np.array([i for i, r in enumerate(records) if r["room"] == room]) for room in rooms]
    rng = np.random.default_rng(0)
    frames = draw_frames(rng, by_room, 8, rooms_per_batch=1)
    assert len(frames) == 8 and len({records[f]["room"] for f in frames}) == 1
    frames = draw_frames(rng, by_room, 8, rooms_per_batch=2)
    assert [records[f]["room"] for f in frames].count(rooms[0]) == 4
    labelled = [i for i, r in enumerate(records) if frame_label(r) is not None]
    ids, input_ids, _ = bank.draw(np.array(labelled), rng)
    texts = tokenizer.batch_decode(input_ids, skip_special_tokens=True)
    labels = [frame_label(records[i]) for i in labelled]
    # label_fraction 1: every labelled frame is captioned by its label or a prompt naming it
    assert all(
        t in {p.format(noun=label).lower() for p in LABEL_TEMPLATES} for t, label in zip(texts, labels, strict=True)
    )
    same = bank.positives(np.array(labelled), ids)
    expected = np.array([[a == b for b in labels] for a in labels])
    assert (same.numpy() == expected).all()


@pytest.mark.e2e
def test_pretrain_cli_rejects_a_size_mismatch_in_one_line(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "models.pretraining.pretrain",
            "--corpus.image_size=64",
            f"--corpus.root={tmp_path}",
            f"--run_dir={tmp_path / 'run'}",
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=120,
    )
    assert out.returncode == 1
    assert out.stderr.strip().splitlines()[-1].startswith("lcla-pretrain-backbone: error: corpus.image_size: 64")


def test_the_shipped_lcla_tiny_loads_by_name_and_by_path():
    from models.backbones import load_backbone

    by_name, by_path = load_backbone("lcla-tiny"), load_backbone(SHIPPED)
    assert by_name.weights_hash() == by_path.weights_hash()
    assert by_name.family == "siglip" and by_name.dims.num_patches == 49
    frame = np.zeros((224, 224, 3), np.uint8)
    patches, pooled = by_name.encode_images(frame)
    assert patches.shape[:2] == (1, 49) and pooled.shape[0] == 1
    assert sum(f.stat().st_size for f in SHIPPED.glob("*.safetensors")) <= 30 * 2**20
    card = (SHIPPED / "README.md").read_text()
    assert "not a general" in card.lower() and "lcla-pretrain-backbone" in card


@pytest.mark.slow
@pytest.mark.e2e
def test_probe_prints_its_table_for_a_tiny_model(tmp_path):
    from models.backbones import save_tiny_backbone

    directory = save_tiny_backbone(tmp_path / "tiny", "siglip", image_size=32, patch_size=8)
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "models.pretraining.probe",
            f"--backbone={directory}",
            "--rooms=[room_b]",
            "--light_levels=[default,very_low]",
            "--frames_per_goal=1",
            f"--output={tmp_path / 'probe.json'}",
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.strip().splitlines()
    assert lines[0].startswith("| room | light | labels | frames | chance | tiny top-1 | untrained top-1 |")
    rows = [line.split(" | ") for line in lines[2:]]
    assert [r[1] for r in rows] == ["default", "very_low"]
    assert all(r[2] == "12" and r[3] == "12" and r[4] == "0.083" for r in rows)
    saved = json.loads((tmp_path / "probe.json").read_text())["rows"]
    assert all(0.0 <= r["top1"] <= 1.0 and r["baseline_top1"] is not None for r in saved)


def test_probe_rejects_an_unknown_light_level_in_one_line(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "models.pretraining.probe", "--light_levels=[dim]", f"--output={tmp_path / 'p.json'}"],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=120,
    )
    assert out.returncode == 1
    assert "lcla-backbone-probe: error: light_levels: expected levels from" in out.stderr
