"""docs/reproducing.md's GPU commands cannot run here (hours, a GPU, a SigLIP2 snapshot), so each is parsed as its
CLI parses it: every flag must exist and decode, as written (``lcla-eval --policies a b c`` would not)."""

from __future__ import annotations

import dataclasses
import shlex
import sys
from pathlib import Path

import pytest
from test_docs import REPO, SCRIPTS, shell_blocks

DOC = REPO / "docs" / "reproducing.md"
COMMANDS = [
    (line, command)
    for line, kind, payload, commands in shell_blocks(DOC)
    if kind == "skip" and payload.startswith("gpu")
    for command in commands
]


def test_the_gpu_run_is_there_with_both_protocols_and_cuda():
    text = " ".join(c for _, c in COMMANDS)
    assert "lcla-train" in text and "lcla-eval" in text
    assert "--protocols='[paper,random]'" in text and "--policy.device=cuda" in text


@pytest.mark.parametrize(("line", "command"), COMMANDS, ids=[f"reproducing.md:{line}" for line, _ in COMMANDS])
def test_a_gpu_command_parses_as_written(line, command, monkeypatch, capsys):
    import importlib.util

    import lcla_data.cli

    words = shlex.split(command, comments=True)
    if words[0] == "scripts/gpu_check.sh":  # its flags are GpuCheckConfig's (scripts/gpu_check.py)
        spec = importlib.util.spec_from_file_location("gpu_check", REPO / "scripts" / "gpu_check.py")
        module = importlib.util.module_from_spec(spec)
        monkeypatch.setitem(sys.modules, "gpu_check", module)  # dataclasses look their module up there
        spec.loader.exec_module(module)
        lcla_data.cli.parse_config("gpu-check", module.GpuCheckConfig, words[1:])
        return
    assert words[0] in SCRIPTS, f"reproducing.md:{line}: {words[0]} is not an lcla command"
    assert not any(w.startswith("$") or w in ("for", "do", "done") for w in words), (
        f"reproducing.md:{line}: write the command out (no shell variables or loops): {command}"
    )
    parsed = []

    def parse_only(verb, config_class, command_fn, argv=None, expected=()):
        parsed.append(lcla_data.cli.parse_config(verb, config_class, argv))

    monkeypatch.setattr(lcla_data.cli, "run_cli", parse_only)
    module = importlib.import_module(SCRIPTS[words[0]].split(":")[0])
    if hasattr(module, "run_cli"):  # imported at the module's top: patched where main() looks it up (else it runs)
        monkeypatch.setattr(module, "run_cli", parse_only)
    monkeypatch.setattr(sys, "argv", words)
    try:
        module.main(words[1:])
    except SystemExit as exc:
        pytest.fail(f"reproducing.md:{line}: {command}\n{capsys.readouterr().err}{exc}")
    assert len(parsed) == 1
    if words[0] == "lcla-train":  # --policy.<field> flags go to the chosen policy's config
        from lerobot.configs import PreTrainedConfig

        import models.policies  # noqa: F401  (registers the types)

        fields = {f.name for f in dataclasses.fields(PreTrainedConfig.get_choice_class(parsed[0].policy.type))}
        unknown = [
            w
            for w in words
            if w.startswith("--policy.")
            and not w.startswith("--policy.type")
            and w[len("--policy.") :].split("=")[0] not in fields
        ]
        assert not unknown, f"reproducing.md:{line}: not fields of the policy config: {unknown}"


def test_the_doc_names_what_each_stage_needs_measured_or_estimated():
    assert (REPO / "scripts" / "gpu_check.sh").is_file()
    text = Path(DOC).read_text()
    table = text[text.index("## What each stage needs") : text.index("## Expected results")]
    assert "| stage | where | disk | memory | time |" in table
    rows = [r for r in table.splitlines() if r.startswith("| ") and not r.startswith("| stage")]
    assert len(rows) >= 5 and all("measured" in r or "estimated" in r or "exact" in r for r in rows)
