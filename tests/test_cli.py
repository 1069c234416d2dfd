"""Every ``lcla-*`` console script answers ``--help`` and keeps heavy imports inside its commands."""

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"
SCRIPTS = tomllib.loads(PYPROJECT.read_text())["project"]["scripts"]
HEAVY = ("torch", "lerobot", "transformers", "rerun", "stable_baselines3")


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_console_script_module_imports_nothing_heavy(name):
    module = SCRIPTS[name].split(":")[0]
    code = f"import sys, {module}; print(','.join(m for m in {HEAVY!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "", f"{name} ({module}) imports {out.stdout.strip()} at module level"


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_console_script_answers_help(name):
    exe = Path(sys.executable).with_name(name)
    assert exe.exists(), f"{exe} is not installed; run make install"
    out = subprocess.run([str(exe), "--help"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "usage" in out.stdout.lower()


REPO = PYPROJECT.parent


def _module_cli(module: str, *args: str, cwd: Path = REPO) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True, timeout=300, cwd=cwd)


def test_run_cli_turns_an_expected_error_into_one_line_and_exit_code_1(capsys):
    from dataclasses import dataclass

    from lcla_data.cli import CommandError, run_cli

    @dataclass
    class Config:
        path: Path = Path("nowhere")  # a file

    def missing(cfg: Config) -> None:
        raise FileNotFoundError(f"{cfg.path}: no such file")

    with pytest.raises(SystemExit) as exc:
        run_cli("probe", Config, missing, ["--path", "x.json"])
    assert str(exc.value) == "lcla-probe: error: x.json: no such file"  # SystemExit(str) exits with code 1

    def hopeless(cfg: Config) -> None:
        raise CommandError("no episode succeeded")

    with pytest.raises(SystemExit, match="^lcla-probe: error: no episode succeeded$"):
        run_cli("probe", Config, hopeless, [])

    def bug(cfg: Config) -> None:
        raise KeyError("a bug keeps its traceback")

    with pytest.raises(KeyError):
        run_cli("probe", Config, bug, [])


@pytest.mark.parametrize(
    ("module", "args", "message"),
    [
        ("recorders.record", ["--root", "{tmp}"], r"^lcla-record: error: .*: already exists; choose another --root"),
        ("lcla_data.augment", ["--src", "{tmp}/none"], r"^lcla-augment: error: .*none: dataset root does not exist"),
        ("lcla_data.browse", ["--root", "{tmp}", "--save", "{tmp}/x.rrd"], r"^lcla-browse: error: .*not a LeRobot"),
        (
            "recorders.sim.room_cli",
            ["--seed", "-1", "--output", "{tmp}/rooms"],
            r"^lcla-room: error: seed: found -1; expected a non-negative integer",
        ),
        ("lcla_data.dataset_cli", ["check", "--root", "{tmp}"], r"^lcla-dataset: error: .*not a LeRobot"),
        ("recorders.expert.evaluate", ["--checkpoint", "{tmp}"], r"^lcla-expert-eval: error: .*"),
        (
            "recorders.expert.analysis",
            ["--checkpoint", "{tmp}", "--output", "{tmp}/a.json"],
            r"^lcla-expert-analysis: error: .*",
        ),
        (
            "recorders.expert.train",
            ["--export_only", "true", "--output_dir", "{tmp}"],
            r"^lcla-train-expert: error: .*export_dir",
        ),
        (
            "models.eval.evaluate",
            ["--policy.path", "{tmp}", "--output_dir", "{tmp}/out"],
            r"^lcla-eval: error: .*no config.json; expected a policy checkpoint",
        ),
        (
            "models.eval.evaluate",
            ["--protocols", "[sideways]", "--output_dir", "{tmp}/out"],
            r"^lcla-eval: error: protocols: expected entries of \['paper', 'random'\], found 'sideways'",
        ),
    ],
)
def test_every_cli_ends_a_bad_input_with_one_error_line(tmp_path, module, args, message):
    import re

    out = _module_cli(module, *[a.format(tmp=tmp_path) for a in args])
    assert out.returncode == 1, out.stderr[-2000:]
    last = out.stderr.strip().splitlines()[-1]
    assert re.match(message, last), out.stderr[-2000:]
    assert "Traceback" not in out.stderr


def test_a_typo_in_a_choice_fails_at_parse_time_and_names_the_choices():
    out = _module_cli("recorders.record", "--keep", "sucess")
    assert out.returncode == 2
    assert "invalid choice: 'sucess' (choose from 'success', 'all')" in out.stderr
    out = _module_cli("recorders.expert.train", "--export", "bset")
    assert out.returncode == 2 and "choose from 'best', 'final'" in out.stderr


def test_configs_nest_the_env_and_video_settings_the_way_lerobot_does():
    from lcla_data.cli import parse_config
    from recorders.expert.train import TrainConfig
    from recorders.record import RecordConfig, _plan

    cfg = parse_config(
        "record",
        RecordConfig,
        [
            "--env.room",
            "room_b",
            "--env.image_size",
            "[64,64]",
            "--env.reward.success_weight",
            "100",
            "--video.crf",
            "30",
        ],
    )
    assert (cfg.env.room, tuple(cfg.env.image_size), cfg.env.reward.success_weight) == ("room_b", (64, 64), 100.0)
    assert cfg.video.crf == 30 and cfg.video.gop == 10
    plan = _plan(cfg.resolved())
    assert plan["env"]["room"] == "room_b" and plan["video"]["crf"] == 30  # a --resume must repeat both
    train = parse_config("train-expert", TrainConfig, ["--env.room", "room_b", "--env.light_level", "low"])
    assert (train.env.room, train.env.light_level) == ("room_b", "low")
    # a --env.* flag changes that field only: the rest keeps TrainConfig.env's factory (random, v1, clipped)
    assert (train.env.start, train.env.physics, train.env.clip_obstacle_features) == ("random", "v1", True)
    assert cfg.env.start == "random"  # RecordConfig's


def test_configs_built_in_python_have_their_choices_checked_too():
    from recorders.record import RecordConfig
    from recorders.sim import EnvConfig

    with pytest.raises(ValueError, match=r"^keep: expected one of \['success', 'all'\], found 'al'$"):
        RecordConfig(keep="al").resolved()
    with pytest.raises(ValueError, match=r"^env\.render_preset: expected one of \['fast', 'full'\], found 'ful'$"):
        RecordConfig(env=EnvConfig(render_preset="ful")).resolved()


def test_every_config_field_has_a_one_line_help():
    import re

    for module in sorted({s.split(":")[0] for s in SCRIPTS.values()}):
        out = _module_cli(module, "--help")
        assert out.returncode == 0, out.stderr
        options = out.stdout.split("\n\n", 2)[-1]  # after usage and argparse's own options
        entries = re.split(r"\n  (?=--)", options)
        missing = [e.split()[0] for e in entries if e.strip().startswith("--") and len(e.split()) < 3]
        assert not missing, f"{module}: fields without help: {missing}"


@pytest.mark.parametrize(
    ("module", "args", "message"),
    [
        ("models.train", ["--dataset.root={tmp}/none", "--output_dir={tmp}/out"], "dataset root does not exist"),
        ("models.eval.evaluate", ["--policies=[{tmp}/none]", "--output_dir={tmp}/out"], "no config.json"),
        ("hub_cards.cli", ["policy", "--path={tmp}/none"], "none"),
        ("lcla_data.dataset_cli", ["check", "--root={tmp}/none"], "none"),
    ],
)
def test_a_bad_input_is_refused_before_any_heavy_import(module, args, message, tmp_path):
    """The one-line refusal comes from checks that need no torch, lerobot or transformers (seconds, not 10-30 s)."""
    argv = [a.replace("{tmp}", str(tmp_path)) for a in args]
    code = (
        f"import json, sys\nfrom {module} import main\ntry:\n    main({argv!r})\nexcept SystemExit as exc:\n"
        f"    print(json.dumps([str(exc.code), [m for m in {HEAVY!r} if m in sys.modules]]))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    refusal, heavy = json.loads(out.stdout.strip().splitlines()[-1])
    assert "error:" in refusal and message in refusal, refusal
    assert heavy == [], f"{module} imported {heavy} before refusing"
