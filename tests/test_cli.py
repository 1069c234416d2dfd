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
