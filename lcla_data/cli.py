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

import dataclasses
import logging
import os
import sys
import typing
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
    for name in ("lcla_data", "recorders", "models", "hub_cards", "__main__"):  # __main__: python -m <module>
        logger = logging.getLogger(name)
        logger.handlers = [handler]
        logger.setLevel(level)
        logger.propagate = False


def _choices(hint: Any) -> tuple | None:
    """The values a ``Literal[...]`` (or ``Literal[...] | None``) annotation allows; None for other types."""
    if typing.get_origin(hint) is typing.Literal:
        return typing.get_args(hint)
    args = typing.get_args(hint)
    literals = [a for a in args if typing.get_origin(a) is typing.Literal]
    if literals and all(typing.get_origin(a) is typing.Literal or a is type(None) for a in args):
        return tuple(v for a in literals for v in typing.get_args(a)) + ((None,) if type(None) in args else ())
    return None


def check_choices(cfg: Any, prefix: str = "") -> None:
    """Raise a ``ValueError`` naming the field when a ``Literal``-typed field of the dataclass ``cfg`` (or
    of a nested one) holds a value outside its choices: what draccus checks at parse time, for configs
    built in Python."""
    hints = typing.get_type_hints(type(cfg))
    for f in dataclasses.fields(cfg):
        value, allowed = getattr(cfg, f.name), _choices(hints.get(f.name))
        if allowed is not None and value not in allowed:
            raise ValueError(f"{prefix}{f.name}: expected one of {list(allowed)}, found {value!r}")
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            check_choices(value, f"{prefix}{f.name}.")


def parse_config[T](verb: str, config_class: type[T], argv: Sequence[str] | None = None) -> T:
    """``draccus.parse`` with the program named ``lcla-<verb>`` (``--help``, ``--config_path``). A value
    draccus cannot decode (``--env.image_size x``, a bad ``--config_path``) exits like argparse does:
    one line ``lcla-<verb>: error: ...`` and code 2."""
    import tempfile

    import draccus
    from draccus.utils import DecodingError

    args = list(sys.argv[1:] if argv is None else argv)
    try:
        try:
            default = config_class()
        except TypeError:  # a required field: nothing to keep
            default = None
        if default is None or any(a == "--config_path" or a.startswith("--config_path=") for a in args):
            return draccus.parse(config_class=config_class, args=args, prog=f"lcla-{verb}")
        # draccus builds a nested dataclass named on the command line (--env.room x) from its class defaults,
        # dropping the outer field's default_factory (TrainConfig.env's random starts and physics v1): parse
        # over the default config written as a file instead, so a flag changes that field only.
        with tempfile.TemporaryDirectory() as tmp:
            defaults = os.path.join(tmp, "defaults.yaml")
            with open(defaults, "w") as f:
                draccus.dump(default, f)
            return draccus.parse(config_class=config_class, config_path=defaults, args=args, prog=f"lcla-{verb}")
    except (DecodingError, *EXPECTED_ERRORS) as exc:
        sys.stderr.write(f"lcla-{verb}: error: {' '.join(str(exc).split())}\n")
        raise SystemExit(2) from exc


def run_cli[T](
    verb: str,
    config_class: type[T],
    command: Callable[[T], Any],
    argv: Sequence[str] | None = None,
    expected: tuple[type[BaseException], ...] = (),
) -> Any:
    """Parse ``config_class`` from ``argv``, configure logging and return ``command(cfg)``; an error in
    ``EXPECTED_ERRORS + (CommandError,) + expected`` exits with ``lcla-<verb>: error: ...`` and code 1."""
    cfg = parse_config(verb, config_class, argv)
    configure_logging()
    try:
        return command(cfg)
    except (*EXPECTED_ERRORS, CommandError, *expected) as exc:
        message = " ".join(str(exc).split()) or type(exc).__name__  # one line, even for a multi-line message
        raise SystemExit(f"lcla-{verb}: error: {message}") from exc
    except KeyboardInterrupt:
        raise SystemExit(f"lcla-{verb}: interrupted") from None
