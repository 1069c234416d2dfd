"""The docs stay true: ``docs/cli.md`` matches the draccus configs, and every shell block in README.md and
docs/ is either run here (offline, small) or marked with why it is not.

Marking (docs/conventions.md, "Shell blocks in docs"): the line before a ```bash fence is
``<!-- run -->`` or ``<!-- run: {"lcla-record": "--num_frames 40", "needs": ["path"]} -->`` (extra flags
appended to a command, repository paths that must exist) or ``<!-- skip: <reason> ... -->`` with a reason
from ``SKIP_REASONS``. The blocks of one file run in order in one scratch directory (a later block
uses what an earlier one wrote)."""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
SCRIPTS = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
SHELL_FENCES = ("```bash", "```sh", "```shell", "```console")
MARKER = re.compile(r"^<!--\s*(run|skip)(?::\s*(.*?))?\s*-->$")
SKIP_REASONS = ("gpu", "hub", "bootstrap", "placeholder", "interactive", "cluster")
TIMEOUT_S = 240


def shell_blocks(path: Path) -> list[tuple[int, str, str, list[str]]]:
    """``(line, kind, payload, command lines)`` of every shell block in ``path``."""
    lines, blocks, i = path.read_text().splitlines(), [], 0
    while i < len(lines):
        if lines[i].strip() in SHELL_FENCES:
            j = i - 1
            while j >= 0 and not lines[j].strip():
                j -= 1
            match = MARKER.match(lines[j].strip()) if j >= 0 else None
            end = next(k for k in range(i + 1, len(lines)) if lines[k].strip() == "```")
            body = "\n".join(lines[i + 1 : end]).replace("\\\n", " ")
            commands, pending = [], ""
            for text in body.splitlines():  # a quoted argument may span lines: join until the quotes close
                pending = f"{pending}\n{text}" if pending else text
                try:
                    shlex.split(pending, comments=True)
                except ValueError:
                    continue
                if pending.strip() and not pending.strip().startswith("#"):
                    commands.append(pending)
                pending = ""
            assert not pending, f"{path}:{i + 1}: unclosed quote in a shell block"
            blocks.append((i + 1, match.group(1) if match else "", (match.group(2) or "") if match else "", commands))
            i = end
        i += 1
    return blocks


BLOCKS = [(path, *block) for path in DOCS for block in shell_blocks(path)]


def test_every_shell_block_is_marked_run_or_skip_with_a_reason():
    problems = [
        f"{p.relative_to(REPO)}:{line}: {kind or 'no marker'} {payload}"
        for p, line, kind, payload, _ in BLOCKS
        if kind not in ("run", "skip") or (kind == "skip" and payload.split(" ")[0] not in SKIP_REASONS)
    ]
    assert not problems, f"shell blocks need <!-- run --> or <!-- skip: one of {SKIP_REASONS} -->: {problems}"


def test_cli_reference_matches_the_configs():
    from hub_cards.cli_reference import OUTPUT, render

    assert OUTPUT.read_text() == render(), "docs/cli.md is stale: python -m hub_cards.cli_reference"


def argv_of(command: str, extra: dict[str, str]) -> list[str]:
    words = shlex.split(command, comments=True)
    name = words[0]
    if name in SCRIPTS:
        head = [sys.executable, "-m", SCRIPTS[name].split(":")[0]]
    elif name.startswith("lerobot-"):
        head = [str(Path(sys.executable).with_name(name))]
    elif name in ("python", "python3"):
        head = [sys.executable]
    else:
        raise AssertionError(f"{command!r}: a run block may call lcla-*, lerobot-* or python only")
    return head + words[1:] + shlex.split(extra.get(name, ""))


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    dirs: dict[Path, Path] = {}

    def get(path: Path) -> Path:
        return dirs.setdefault(path, tmp_path_factory.mktemp(path.stem))

    return get


RUN = [
    pytest.param(*b, id=f"{b[0].relative_to(REPO)}:{b[1]}", marks=pytest.mark.xdist_group(f"docs:{b[0].name}"))
    for b in BLOCKS
    if b[2] == "run"
]  # a page's blocks share one worker (make test: --dist loadgroup) and run in order in its scratch directory


@pytest.mark.slow
@pytest.mark.parametrize(("path", "line", "kind", "payload", "commands"), RUN)
def test_shell_block_runs_offline(path, line, kind, payload, commands, scratch):
    extra = json.loads(payload) if payload else {}
    missing = [n for n in extra.get("needs", []) if not (REPO / n).exists()]
    if missing:
        pytest.skip(f"needs {missing} (not in this checkout yet)")
    env = {
        **os.environ,
        "HF_HUB_OFFLINE": "1",
        "MUJOCO_GL": "egl",
        "PYOPENGL_PLATFORM": "egl",
        "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
        "LCLA_LOG_LEVEL": "WARNING",
        "LCLA_CACHE": str(scratch(path) / "embedding_cache"),
    }  # lcla-train's cache stays in the scratch dir
    for command in commands:
        argv = argv_of(command, extra)
        result = subprocess.run(argv, cwd=scratch(path), env=env, capture_output=True, text=True, timeout=TIMEOUT_S)
        assert result.returncode == 0, f"{path.name}:{line}: {command}\n{result.stderr[-3000:]}"
