"""What every ``lcla-*`` command shares: parse a draccus config, configure logging, run, and end an
expected failure with one line.

Use it as the whole body of a console script's ``main``::

    def main(argv: list[str] | None = None) -> None:
        run_cli("record", RecordConfig, record_command, argv)

``record_command(cfg)`` does the work and logs through its module's ``logging.getLogger(__name__)``.
An expected failure (``EXPECTED_ERRORS``: bad paths, configs, datasets, checkpoints; every lcla error
class is a ``ValueError``) ends as ``lcla-record: error: <message>`` on stderr with exit code 1; a bug
still shows its traceback. A command whose own checks raise another type passes it in ``expected``.
This module imports nothing heavy, so ``--help`` stays fast.
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Callable, Sequence
from typing import Any

# Bad input: OSError covers missing files, existing targets and permissions; ValueError covers
# DatasetError, RoomSpecError, ExpertCheckpointError and every config check.
EXPECTED_ERRORS: tuple[type[BaseException], ...] = (OSError, ValueError)
LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"
LOG_LEVEL_ENV = "LCLA_LOG_LEVEL"  # e.g. LCLA_LOG_LEVEL=DEBUG lcla-record ...


class CommandError(RuntimeError):
    """An expected failure a command detects itself (e.g. "no episode succeeded"), reported in one line."""


def configure_logging(level: str | int | None = None) -> None:
    """The lcla loggers to stderr, one line per message (``$LCLA_LOG_LEVEL``, default INFO); tqdm bars
    stay on stderr beside them. Library modules only ever call ``logging.getLogger(__name__)``."""
    level = level or os.environ.get(LOG_LEVEL_ENV, "INFO")
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter(LOG_FORMAT, datefmt="%H:%M:%S"))
    for name in ("lcla_data", "recorders", "models", "hub_cards"):
        logger = logging.getLogger(name)
        logger.handlers = [handler]
        logger.setLevel(level)
        logger.propagate = False


def parse_config[T](verb: str, config_class: type[T], argv: Sequence[str] | None = None) -> T:
    """``draccus.parse`` with the program named ``lcla-<verb>`` (``--help``, ``--config_path``)."""
    import draccus

    return draccus.parse(config_class=config_class, args=argv, prog=f"lcla-{verb}")


def run_cli[T](verb: str, config_class: type[T], command: Callable[[T], Any], argv: Sequence[str] | None = None,
            expected: tuple[type[BaseException], ...] = ()) -> Any:
    """Parse ``config_class`` from ``argv``, configure logging and return ``command(cfg)``; an error in
    ``EXPECTED_ERRORS + (CommandError,) + expected`` exits with ``lcla-<verb>: error: ...`` and code 1."""
    cfg = parse_config(verb, config_class, argv)
    configure_logging()
    try:
        return command(cfg)
    except (*EXPECTED_ERRORS, CommandError, *expected) as exc:
        message = str(exc).strip() or type(exc).__name__
        raise SystemExit(f"lcla-{verb}: error: {message}") from exc
    except KeyboardInterrupt:
        raise SystemExit(f"lcla-{verb}: interrupted") from None
