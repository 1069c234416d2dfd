"""The trained policies lcla ships (``models/policies/checkpoints/<name>``): names resolve like the experts' do
(``lcla-eval --policies='[lclaa-results,pela-results,lcbc-results]'``), and each carries the evaluation its card's
``model-index`` was written from (``eval_results.json``: its rows of ``docs/results.md``'s run). Torch-free."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

SHIPPED_POLICIES = Path(__file__).resolve().parent / "policies" / "checkpoints"
EVAL_RESULTS = "eval_results.json"  # beside the weights: {"protocols": {protocol: {type: row}}, "source": ...}


def shipped_policy_names() -> list[str]:
    return (
        sorted(p.name for p in SHIPPED_POLICIES.iterdir() if (p / "config.json").is_file())
        if SHIPPED_POLICIES.is_dir()
        else []
    )


def policy_dir(name_or_path: str | Path) -> Path:
    """A shipped policy's folder for a bare shipped name that is no path here; anything else as given."""
    path = Path(name_or_path)
    if not path.exists() and len(path.parts) == 1 and (SHIPPED_POLICIES / path.name / "config.json").is_file():
        return SHIPPED_POLICIES / path.name
    return path


def shipped_rows(protocol: str = "paper") -> dict[str, dict[str, Any]]:
    """policy type -> its shipped evaluation row under ``protocol`` (for ``main_table``), over every shipped
    policy that carries ``eval_results.json``."""
    rows: dict[str, dict[str, Any]] = {}
    for name in shipped_policy_names():
        path = SHIPPED_POLICIES / name / EVAL_RESULTS
        if path.is_file():
            for key, row in json.loads(path.read_text())["protocols"].get(protocol, {}).items():
                rows[key] = row
    return rows
