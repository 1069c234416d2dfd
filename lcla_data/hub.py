"""Pushing an artefact folder to the Hugging Face Hub: one check and one push for ``lcla-record``,
``lcla-train`` and ``lcla-card`` (``--push_to_hub true``).

``check_can_push`` runs before a command does any work, so an offline machine (``HF_HUB_OFFLINE=1``, the
Makefile's default) fails in one line instead of after an hour of recording. ``push_folder`` uploads
with the user's token (``huggingface-cli login`` or ``$HF_TOKEN``)."""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Literal

from lcla_data.cli import CommandError

logger = logging.getLogger(__name__)

RepoType = Literal["dataset", "model"]


def hub_offline() -> bool:
    """Whether the Hub is off limits (``HF_HUB_OFFLINE`` / ``TRANSFORMERS_OFFLINE``, also as set after import)."""
    from huggingface_hub import constants

    env = os.environ.get("HF_HUB_OFFLINE") or os.environ.get("TRANSFORMERS_OFFLINE") or ""
    return constants.HF_HUB_OFFLINE or env.strip().upper() in {"1", "ON", "YES", "TRUE"}


def check_can_push(repo_id: str | None) -> None:
    """Raise ``CommandError`` (one line) when a push could not happen: offline, or no repo id."""

    if not repo_id:
        raise CommandError("push_to_hub: no Hub repo id given; pass --hub_repo_id <user>/<name>")
    if hub_offline():
        value = os.environ.get("HF_HUB_OFFLINE", "1")
        raise CommandError(
            f"push_to_hub: HF_HUB_OFFLINE={value} (offline), cannot push to {repo_id}; unset it "
            "(the Makefile sets it) or drop --push_to_hub"
        )


def push_folder(
    folder: Path, repo_id: str, repo_type: RepoType, message: str, allow_patterns: list[str] | None = None
) -> str:
    """Create ``repo_id`` if needed and upload ``folder`` (only ``allow_patterns`` when given); returns the
    commit URL."""
    from huggingface_hub import HfApi

    check_can_push(repo_id)
    api = HfApi()
    api.create_repo(repo_id, repo_type=repo_type, exist_ok=True)
    info = api.upload_folder(
        folder_path=str(folder),
        repo_id=repo_id,
        repo_type=repo_type,
        commit_message=message,
        allow_patterns=allow_patterns,
    )
    logger.info(
        "pushed %s to https://huggingface.co/%s%s", folder, "datasets/" if repo_type == "dataset" else "", repo_id
    )
    return str(info)
