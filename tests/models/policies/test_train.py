"""``lcla-train``: a short run on a tiny recording lowers the validation loss, writes its logs and
checkpoints, resumes, and ends bad input with one line."""

from __future__ import annotations

import csv
import json

import pytest
from policy_helpers import train_args


def run(argv):
    from models.train import main

    main([str(a) for a in argv])


def rows(path):
    return list(csv.DictReader(path.open()))


@pytest.fixture(scope="module")
def trained(backbone_dir, policy_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("lcla-train") / "lclaa"
    run(train_args("lclaa", backbone_dir, policy_dataset, out, "--epochs=3"))
    return out


@pytest.mark.slow
def test_a_short_run_lowers_the_validation_loss_and_writes_logs_and_checkpoints(trained):
    val = rows(trained / "val_log.csv")
    assert [int(r["epoch"]) for r in val] == [1, 2, 3]
    assert float(val[-1]["loss"]) < float(val[0]["loss"])
    assert {"latent_mse", "latent_cosine", "action_mse"} <= set(val[0])
    train = rows(trained / "train_log.csv")
    assert {"contrastive", "latent_mse", "action_consistency"} <= set(train[0])
    assert (trained / "loss_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert any((trained / "tensorboard").iterdir())
    last = (trained / "checkpoints" / "last").resolve()
    assert last.name == f"{int(val[-1]['step']):06d}"
    record = json.loads((last / "pretrained_model" / "lcla_train_config.json").read_text())
    assert record["validation"]["loss"] == pytest.approx(float(val[-1]["loss"]))


@pytest.mark.slow
def test_the_checkpoint_loads_and_acts(trained, frame_batch):
    from lerobot.policies.factory import get_policy_class

    policy = get_policy_class("lclaa").from_pretrained(trained / "checkpoints" / "last" / "pretrained_model")
    assert policy.select_action(frame_batch).shape == (frame_batch["action"].shape[0], 2)


@pytest.mark.slow
def test_resume_continues_from_the_last_checkpoint(trained, backbone_dir, policy_dataset, tmp_path):
    import shutil

    out = tmp_path / "resumed"
    shutil.copytree(trained, out, symlinks=True)
    before = rows(out / "val_log.csv")
    run(train_args("lclaa", backbone_dir, policy_dataset, out, "--epochs=4", "--resume=true"))
    after = rows(out / "val_log.csv")
    assert after[:3] == before and int(after[3]["epoch"]) == 4
    steps_per_epoch = int(before[0]["step"])
    assert int(after[3]["step"]) == 4 * steps_per_epoch


def test_a_missing_dataset_ends_with_one_line(backbone_dir, tmp_path, capsys):
    with pytest.raises(SystemExit, match=r"^lcla-train: error: .*nope.*does not exist") as err:
        run(train_args("pela", backbone_dir, tmp_path / "nope", tmp_path / "out", "--epochs=1"))
    assert "\n" not in str(err.value)


def test_an_existing_output_dir_is_refused_unless_resuming(backbone_dir, policy_dataset, tmp_path):
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "something").write_text("x")
    with pytest.raises(SystemExit, match=r"^lcla-train: error: output_dir: .* exists and is not empty"):
        run(train_args("pela", backbone_dir, policy_dataset, tmp_path / "out", "--epochs=1"))
    with pytest.raises(SystemExit, match=r"^lcla-train: error: output_dir: nothing to resume"):
        run(train_args("pela", backbone_dir, policy_dataset, tmp_path / "new", "--resume=true"))


def test_a_latent_width_that_is_no_expert_tap_ends_with_one_line(backbone_dir, policy_dataset, tmp_path):
    with pytest.raises(SystemExit, match=r"^lcla-train: error: policy\.latent_dim: expected one of"):
        run(train_args("lclaa", backbone_dir, policy_dataset, tmp_path / "out", "--policy.latent_dim=64"))


@pytest.mark.slow
def test_training_on_cached_features_matches_training_on_decoded_frames(
    trained, backbone_dir, policy_dataset, tmp_path
):
    out = tmp_path / "cached"
    args = [a for a in train_args("lclaa", backbone_dir, policy_dataset, out, "--epochs=3") if a != "--cache=false"]
    run([*args, f"--cache_dir={tmp_path / 'cache'}"])
    assert len(list((tmp_path / "cache").iterdir())) == 5  # one cache per camera view
    for cached, decoded in zip(rows(out / "val_log.csv"), rows(trained / "val_log.csv"), strict=True):
        for key in ("loss", "latent_mse", "action_mse"):  # the cache stores float16 features
            assert float(cached[key]) == pytest.approx(float(decoded[key]), rel=1e-3)


@pytest.mark.slow
def test_cache_views_camera_caches_the_camera_view_and_encodes_the_augmented_ones(
    backbone_dir, policy_dataset, tmp_path, capsys
):
    args = [a for a in train_args("pela", backbone_dir, policy_dataset, tmp_path / "out") if a != "--cache=false"]
    run([*args, "--steps=1", "--cache_views=camera", f"--cache_dir={tmp_path / 'cache'}"])
    log = capsys.readouterr().err  # lcla-train logs to stderr (lcla_data.cli.configure_logging)
    assert (
        "cache_views=camera: 1 view(s) cached (observation.images.ego), 4 view(s) encoded by the backbone "
        "every step" in log
    )
    assert "float16 = " in log and "usable at" in log
    assert [p.name for p in (tmp_path / "cache").iterdir()] == ["observation.images.ego"]
    assert (tmp_path / "out" / "checkpoints" / "last" / "pretrained_model" / "config.json").is_file()


@pytest.mark.slow
def test_cache_false_is_logged_as_the_on_the_fly_choice(backbone_dir, policy_dataset, tmp_path, capsys):
    run([*train_args("pela", backbone_dir, policy_dataset, tmp_path / "out"), "--steps=1"])
    assert (
        "embedding cache off (--cache=false): the backbone encodes every view of every batch (on_the_fly)"
        in capsys.readouterr().err
    )


@pytest.mark.parametrize("space", [False, True], ids=["equals", "space"])
def test_policy_flags_reach_the_config_with_or_without_an_equals_sign(space):
    from models.train import make_policy_config, split_policy_args

    def flag(name, value):
        return [f"--policy.{name}", value] if space else [f"--policy.{name}={value}"]

    argv = [
        "--policy.type",
        "lclaa",
        *flag("hidden_dim", "256"),
        "--dataset.root",
        "data",
        *flag("score_hidden_dim", "128"),
        "--epochs=2",
    ]
    train_args, policy_args = split_policy_args(argv)
    assert train_args == ["--policy.type", "lclaa", "--dataset.root", "data", "--epochs=2"]
    config = make_policy_config("lclaa", policy_args, "cpu")
    assert (config.hidden_dim, config.score_hidden_dim) == (256, 128)
    _, policy_args = split_policy_args(flag("hidden_dims", "[64,32]"))  # a list value, as lerobot-train writes it
    assert make_policy_config("pela", policy_args, "cpu").hidden_dims == [64, 32]


def test_a_policy_flag_without_its_value_ends_with_one_line(backbone_dir, policy_dataset, tmp_path):
    args = train_args("lclaa", backbone_dir, policy_dataset, tmp_path / "out", "--policy.hidden_dim", "--epochs=1")
    with pytest.raises(SystemExit, match=r"^lcla-train: error: --policy\.\*: not valid for policy type 'lclaa'"):
        run(args)
    assert not (tmp_path / "out").exists()


def test_a_dataset_without_augmented_views_is_refused_in_one_line(backbone_dir, shared_dataset, tmp_path):
    with pytest.raises(SystemExit) as err:
        run(train_args("lcbc", backbone_dir, shared_dataset, tmp_path / "out", "--epochs=1"))
    message = str(err.value)
    assert message.startswith(f"lcla-train: error: {shared_dataset}: 1 of the 5 policy.train_views")
    assert "run lcla-augment" in message and "--allow_single_view=true" in message and "\n" not in message
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_allow_single_view_trains_on_the_one_view_and_says_so(backbone_dir, shared_dataset, tmp_path, capsys):
    out = tmp_path / "out"
    run(train_args("lcbc", backbone_dir, shared_dataset, out, "--steps=1", "--allow_single_view=true"))
    assert f"WARNING models.train_data: {shared_dataset} has no augmented camera views" in capsys.readouterr().err
    assert (out / "checkpoints" / "last" / "pretrained_model" / "config.json").exists()
