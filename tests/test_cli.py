"""Every ``lcla-*`` console script answers ``--help`` and keeps heavy imports inside its commands."""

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


@pytest.mark.parametrize(("module", "args", "message"), [
    ("recorders.record", ["--root", "{tmp}"], r"^lcla-record: error: .*: already exists; choose another --root"),
    ("lcla_data.augment", ["--src", "{tmp}/none"], r"^lcla-augment: error: .*none: dataset root does not exist"),
    ("lcla_data.browse", ["--root", "{tmp}", "--save", "{tmp}/x.rrd"], r"^lcla-browse: error: .*not a LeRobot"),
])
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
