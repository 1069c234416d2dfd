"""Rerun's web viewer as a child process: ``serve_web`` serves recordings until SIGINT or SIGTERM, then stops the
viewer and every process it started (``lcla-browse --web``, ``lcla-eval --web``).

The viewer binary is started directly (``rerun_executable``), in its own session and process group, so a Ctrl-C in
the terminal reaches this process only, which then stops the whole group (``stop_process_group``); the stop signals
are recorded rather than obeyed while it serves (``recording_stop_signals``) so its cleanup always runs.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from .cli import CommandError

logger = logging.getLogger(__name__)


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def recording_stop_signals() -> Iterator[list[str]]:
    """Inside: SIGINT and SIGTERM are appended (by name) to the yielded list instead of ending the process, so
    a serving loop sees them and its cleanup runs uninterrupted; the previous handlers come back on exit."""
    received: list[str] = []

    def record(signum: int, _frame: Any) -> None:
        received.append(signal.Signals(signum).name)

    previous = {s: signal.signal(s, record) for s in STOP_SIGNALS}
    try:
        yield received
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def stop_process_group(process: subprocess.Popen, timeout: float = 10.0) -> None:
    """SIGTERM to ``process``'s group (it leads its own session), then SIGKILL to whatever is left of it after
    ``timeout`` seconds; returns once the leader is reaped and no process of the group remains."""
    group = process.pid

    def signal_group(signum: int) -> bool:
        try:
            os.killpg(group, signum)
            return True
        except ProcessLookupError:  # the group is empty
            return False

    signal_group(signal.SIGTERM)
    deadline = time.monotonic() + timeout
    try:
        process.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        pass
    while signal_group(0) and time.monotonic() < deadline:  # anything the viewer started
        time.sleep(0.05)
    if signal_group(signal.SIGKILL):
        logger.warning("web viewer: still running %.0f s after SIGTERM, killed", timeout)
    process.wait()


def rerun_executable() -> str:
    """The viewer binary ``python -m rerun`` runs (``$RERUN_CLI_PATH`` overrides it there too), started directly:
    the wrapper would leave it orphaned when killed, and no Python process sits between us and the viewer."""
    import rerun_cli

    return os.environ.get("RERUN_CLI_PATH") or str(Path(rerun_cli.__file__).with_name("rerun"))


def serve_web(rrd: Path | list[Path], host: str = "127.0.0.1", port: int = 9090) -> None:
    """Serve ``rrd`` (one file or several) in Rerun's web viewer on ``host`` (HTTP ``port``, gRPC ``port + 1``)
    until SIGINT (Ctrl-C) or SIGTERM, then stop the viewer and every process it started. Reads nothing from
    stdin, so it serves under nohup or without a terminal too. Call it from the main thread (signal handlers)."""
    command = [
        rerun_executable(),
        "--serve-web",
        "--bind",
        host,
        "--web-viewer-port",
        str(port),
        "--port",
        str(port + 1),
        *map(str, rrd if isinstance(rrd, list) else [rrd]),
    ]
    with recording_stop_signals() as received:  # before the viewer starts: no signal can skip its cleanup
        # Its own session and process group: a Ctrl-C in the terminal reaches this process only, which then
        # stops the whole group (the viewer and anything it starts).
        process = subprocess.Popen(command, start_new_session=True, stdin=subprocess.DEVNULL)
        try:
            logger.info("web viewer: http://%s:%d (serving %s); stop it with Ctrl-C or SIGTERM", host, port, rrd)
            while not received and process.poll() is None:
                time.sleep(0.1)
            if not received:
                raise CommandError(
                    f"web viewer on {host}:{port}: exited with code {process.returncode} (port {port} "
                    f"or {port + 1} in use?); expected it to serve until SIGINT or SIGTERM"
                )
            logger.info("%s: stopping the web viewer", received[0])
        finally:
            stop_process_group(process)
