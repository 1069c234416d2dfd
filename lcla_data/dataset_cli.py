"""``lcla-dataset check|repair``: a dataset's files and meta/episodes pointers, checked whole or repaired in place.

``check`` runs ``lcla_data.dataset.check_dataset`` (what lcla runs before publishing any write: every data file
whole and its rows adding up to ``meta/info.json``, every video there and decodable, every ``meta/episodes``
pointer resolving, LeRobot's metadata loader, the first row of each data file cast to the features); ``repair``
rewrites the pointer columns from the files (``lcla_data.integrity.repair_pointers``)."""

from __future__ import annotations

import logging
import sys
from dataclasses import dataclass
from pathlib import Path

from .cli import run_cli
from .dataset import check_dataset
from .info import read_info
from .integrity import repair_pointers

logger = logging.getLogger(__name__)


@dataclass
class DatasetCommandConfig:
    """``lcla-dataset check|repair`` settings."""

    root: Path = Path("outputs/datasets/room_a_expert")  # the LeRobot dataset to check or repair in place


def _check_command(cfg: DatasetCommandConfig) -> None:
    check_dataset(cfg.root)
    info = read_info(cfg.root)
    logger.info(
        "%s: ok, every file whole and every meta/episodes pointer resolves (%d episodes, %d frames)",
        cfg.root,
        info["total_episodes"],
        info["total_frames"],
    )


def _repair_command(cfg: DatasetCommandConfig) -> None:
    rewritten = repair_pointers(cfg.root)
    logger.info("%s: repaired, %d episodes file(s) rewritten; every pointer resolves", cfg.root, rewritten)


COMMANDS = {"check": _check_command, "repair": _repair_command}
USAGE = f"""usage: lcla-dataset {{{",".join(COMMANDS)}}} [--root PATH]

  check   verify every data and video file is whole, every pointer column in meta/episodes resolves and
          LeRobot's loader accepts the metadata and features
  repair  rewrite the meta/episodes and data pointer columns from the files, atomically, then check

Run `lcla-dataset <command> --help` for the command's options."""


CLI_REFERENCE_ARGS = [[]] + [[command] for command in COMMANDS]  # docs/cli.md: the usage, then each command


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] in (["-h"], ["--help"]):
        print(USAGE)
        return
    if not argv or argv[0] not in COMMANDS:
        found = repr(argv[0]) if argv else "nothing"
        raise SystemExit(f"lcla-dataset: error: expected a command, one of {list(COMMANDS)}, found {found}")
    command = argv.pop(0)
    run_cli("dataset", DatasetCommandConfig, COMMANDS[command], argv)


if __name__ == "__main__":
    main()
