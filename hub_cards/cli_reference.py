"""``docs/cli.md``, the CLI reference, rendered from the draccus configs of every console script in
``pyproject.toml`` (their ``--help``). Regenerate with ``python -m hub_cards.cli_reference``;
``tests/docs/test_docs.py`` fails when the file is stale.

A module whose command takes a leading word (``lcla-card dataset ...``) lists its variants in
``CLI_REFERENCE_ARGS``; each is rendered as its own section."""

from __future__ import annotations

import contextlib
import importlib
import io
import logging
import os
import sys
import tomllib
from pathlib import Path

logger = logging.getLogger(__name__)

REPO = Path(__file__).resolve().parents[1]
OUTPUT = REPO / "docs" / "cli.md"
WIDTH = "100"  # argparse wraps to $COLUMNS: fixed, so the file does not depend on the terminal

HEADER = """# CLI reference

Every `lcla-*` console script, its flags, their defaults and their one-line help, as `--help` prints them.
Generated from the draccus configs by `python -m hub_cards.cli_reference`; do not edit by hand
(`tests/docs/test_docs.py` fails when it is stale). Conventions: [conventions.md](conventions.md).
"""


def scripts(pyproject: Path = REPO / "pyproject.toml") -> dict[str, str]:
    """``{console script: "module:function"}`` from ``pyproject.toml``."""
    return tomllib.loads(pyproject.read_text())["project"]["scripts"]


def help_text(target: str, args: list[str]) -> str:
    """What ``<script> *args --help`` prints, run in this process."""
    module_name, func = target.split(":")
    main = getattr(importlib.import_module(module_name), func)
    out = io.StringIO()
    old_columns, old_argv = os.environ.get("COLUMNS"), sys.argv
    os.environ["COLUMNS"] = WIDTH
    sys.argv = [module_name, *args, "--help"]  # a main that reads sys.argv itself
    try:
        with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):
            main([*args, "--help"])
    finally:
        sys.argv = old_argv
        if old_columns is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old_columns
    return out.getvalue().rstrip() + "\n"


def render() -> str:
    """The whole of ``docs/cli.md``."""
    sections = [HEADER]
    entries = sorted(scripts().items())
    sections.append("\n".join(f"- [`{name}`](#{name})" for name, _ in entries) + "\n")
    for name, target in entries:
        module = importlib.import_module(target.split(":")[0])
        doc = (module.__doc__ or "").strip().split("\n\n")[0]
        sections.append(f"## {name}\n\n`{target}`: {' '.join(doc.split())}\n")
        for args in getattr(module, "CLI_REFERENCE_ARGS", [[]]):
            title = f"### `{name} {' '.join(args)}`\n\n" if args else ""
            sections.append(f"{title}```text\n{help_text(target, args)}```\n")
    return "\n".join(sections)


def main(argv: list[str] | None = None) -> None:
    """Write ``docs/cli.md`` (``--check``: exit 1 when it is stale instead)."""
    args = list(sys.argv[1:] if argv is None else argv)
    text = render()
    if "--check" in args:
        if not OUTPUT.is_file() or OUTPUT.read_text() != text:
            raise SystemExit(f"{OUTPUT}: stale; regenerate with python -m hub_cards.cli_reference")
        return
    OUTPUT.write_text(text)
    logging.getLogger(__name__).info("wrote %s", OUTPUT)


if __name__ == "__main__":
    main()
