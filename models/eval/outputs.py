"""What ``lcla-eval`` writes under ``output_dir/<suite>/`` and how an interrupted run is resumed.

* ``eval_config.json``: the run's settings, written first; ``--resume=true`` continues only a run with the same
  settings (``RUN_ONLY_FIELDS`` aside: how the run goes, not what it measures).
* ``episodes.jsonl``: one line per episode, appended and flushed as each ends, in job order (an episode that ends
  before an earlier one of its block waits for it), so a killed run keeps every line it wrote and its lines are
  always the first jobs of the run. A half-written last line is dropped on resume, never read.
* ``results.json`` and ``table.md``: rewritten whole (temp file, then rename) after each evaluation;
  ``results.json`` says ``"complete": false`` until the last episode is in, then ``true``.

An existing non-empty directory is refused unless ``--resume=true``: a new run never wipes an old one's results
(one holding only ``eval_config.json`` and no episode, a run stopped before its first, counts as empty).
A resumed run skips every (policy, room, protocol, goal, episode) job already in ``episodes.jsonl`` and plays the
rest with the same per-job seeds and prompts (``models.eval.evaluate.make_jobs``), so its episodes and metrics are
those of an uninterrupted run; timings (episodes/s, inference ms) are measured on the episodes it played.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import threading
from pathlib import Path
from typing import Any

from lcla_data.files import read_json

logger = logging.getLogger(__name__)

EPISODES, RESULTS, TABLE, RUN_CONFIG = "episodes.jsonl", "results.json", "table.md", "eval_config.json"
# Settings a resumed run may change: they decide how it runs (speed, logging, viewers), not which episodes it plays
# or what they measure (num_envs, workers and fast_backbone change no outcome: docs/eval.md "Batched").
RUN_ONLY_FIELDS = (
    "resume",
    "progress",
    "web",
    "web_host",
    "web_port",
    "rerun",
    "rerun_episodes",
    "num_envs",
    "workers",
    "fast_backbone",
    "output_dir",
    "executor",
)


def config_record(cfg: Any) -> dict[str, Any]:
    """The dataclass ``cfg`` as plain JSON values (paths as strings, tuples as lists)."""
    return json.loads(json.dumps(dataclasses.asdict(cfg), default=str))


def _flat(values: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in values.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def read_episode_lines(path: Path) -> tuple[list[dict[str, Any]], list[int]]:
    """The complete lines of ``episodes.jsonl`` as dicts and the byte offset where each ends; a last line without
    its newline (a run killed while writing it) is left out. A complete line that is not JSON is refused."""
    data = path.read_bytes()
    lines, ends, start = [], [], 0
    while (end := data.find(b"\n", start)) != -1:
        try:
            lines.append(json.loads(data[start:end]))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ValueError(
                f"{path}: line {len(lines) + 1} is not valid JSON ({exc}); expected one episode per "
                "line (only a half-written last line is dropped on resume)"
            ) from exc
        ends.append(end + 1)
        start = end + 1
    return lines, ends


def _matches(line: dict[str, Any], context: dict[str, Any]) -> bool:
    return all(line.get(k) == v for k, v in context.items())


class Outputs:
    """The output directory of one suite. The constructor only checks (nothing is written before ``open``): a
    non-empty directory needs ``resume``, and then the settings it was started with."""

    def __init__(self, directory: Path, config: dict[str, Any], resume: bool = False):
        self.directory = Path(directory)
        self.episodes = self.directory / EPISODES
        self.config = config
        self.results: dict[str, Any] = {}
        self.previous: dict[str, Any] = {}  # results.json of the run being resumed
        self.done: list[dict[str, Any]] = []  # its episode lines, read back
        self._ends: list[int] = []  # byte offset after each of those lines
        self.resumed = False
        self.share: Any = None  # a task of a distributed run: the jobs it plays (models.eval.distributed.JobShare)
        self.adopted = False  # the merge of a distributed run: done holds its tasks' lines (adopt)
        self.adopted_written: list[dict[str, Any]] = []
        if self.directory.exists() and not self.directory.is_dir():
            raise NotADirectoryError(f"{self.directory}: a file; expected an output directory")
        entries = sorted(p.name for p in self.directory.iterdir()) if self.directory.is_dir() else []
        empty_episodes = self.episodes.is_file() and not self.episodes.stat().st_size
        unplayed = {RUN_CONFIG} | ({EPISODES} if empty_episodes else set())
        if set(entries) <= unplayed:  # nothing, or a run that stopped before its first episode: nothing to lose
            return
        if not resume:
            shown = ", ".join(entries[:4]) + (", ..." if len(entries) > 4 else "")
            raise FileExistsError(
                f"{self.directory}: holds an earlier run ({shown}); expected a new or empty "
                "directory: pass --resume=true to continue that run, or another --output_dir"
            )
        stored = read_json(self.directory / RUN_CONFIG, "settings of the lcla-eval run to resume")
        ours, theirs = _flat(config), _flat(stored if isinstance(stored, dict) else {})
        differ = sorted(
            k
            for k in ours.keys() | theirs.keys()
            if k.split(".")[0] not in RUN_ONLY_FIELDS and ours.get(k) != theirs.get(k)
        )
        if differ:
            key = differ[0]
            more = f" ({len(differ)} settings differ: {', '.join(differ)})" if len(differ) > 1 else ""
            raise ValueError(
                f"{self.directory / RUN_CONFIG}: {key}: the run to resume has {theirs.get(key)!r}, this "
                f"one {ours.get(key)!r}{more}; expected the interrupted run's settings"
            )
        if self.episodes.is_file():
            self.done, self._ends = read_episode_lines(self.episodes)
        if (self.directory / RESULTS).is_file():
            self.previous = read_json(self.directory / RESULTS, "results.json of the lcla-eval run to resume")
        self.resumed = True

    @property
    def complete(self) -> bool:
        """The run in the directory finished already (its ``results.json`` says ``complete: true``)."""
        return self.previous.get("complete") is True

    def adopt(self, lines: list[dict[str, Any]], previous: dict[str, Any]) -> None:
        """The merge of a distributed run (``models.eval.distributed``): its tasks' episode lines are this run's
        finished episodes, written again to ``episodes.jsonl`` block by block in job order (``write_block``), and
        ``previous`` holds the tasks' timings."""
        self.done, self._ends, self.previous, self.adopted = list(lines), [], previous, True

    def write_block(self, context: dict[str, Any], records: list[dict[str, Any]]) -> None:
        """Append one block's read-back records (in job order) to ``episodes.jsonl``, as ``EpisodeWriter`` writes
        them (the merge of a distributed run)."""
        with self.episodes.open("a") as f:
            for r in records:
                line = {**context, **{k: v for k, v in r.items() if k != "trace"}}
                f.write(json.dumps(line) + "\n")
                self.adopted_written.append(line)

    def open(self) -> None:
        """Create the directory and ``eval_config.json`` (a new run), or drop a half-written last episode line (a
        resumed one), or empty ``episodes.jsonl`` (a merge: written again whole)."""
        self.directory.mkdir(parents=True, exist_ok=True)
        if self.adopted:
            self.episodes.write_text("")
            return
        if not self.resumed:
            self.write(RUN_CONFIG, json.dumps(self.config, indent=2) + "\n")
            self.episodes.write_text("")
            return
        logger.info(
            "resuming %s: %d finished episode(s) read back from %s", self.directory, len(self.done), self.episodes.name
        )
        if not self.episodes.is_file():
            self.episodes.write_text("")
        self._truncate(self._ends[-1] if self._ends else 0)

    def _truncate(self, size: int) -> None:
        if self.episodes.stat().st_size != size:
            logger.info(
                "%s: dropping %d byte(s) after the last finished episode line",
                self.episodes,
                self.episodes.stat().st_size - size,
            )
            os.truncate(self.episodes, size)

    def finished(self, context: dict[str, Any]) -> dict[tuple[str, int], dict[str, Any]]:
        """``{(goal, index): line}`` of the episodes of ``context`` (policy, room, protocol, ...) read back."""
        return {(line["goal"], line["index"]): line for line in self.done if _matches(line, context)}

    def restart(self, context: dict[str, Any]) -> None:
        """Forget the read-back episodes of ``context`` and cut them from ``episodes.jsonl``, to play its block again
        whole (the noise suite: one noise generator per block). They are the file's last lines: lines are written in
        job order, so only the block being played can be partial."""
        positions = [i for i, line in enumerate(self.done) if _matches(line, context)]
        if not positions:
            return
        if positions != list(range(positions[0], len(self.done))):
            raise ValueError(
                f"{self.episodes}: the episodes of {context} are not its last lines; expected a file "
                "lcla-eval wrote (in job order)"
            )
        start = self._ends[positions[0] - 1] if positions[0] else 0
        logger.info(
            "%s: playing %s again from its first episode (%d were finished)", self.episodes, context, len(positions)
        )
        self._truncate(start)
        del self.done[positions[0] :]
        del self._ends[positions[0] :]

    def writer(self, context: dict[str, Any]) -> EpisodeWriter:
        return EpisodeWriter(self.episodes, context)

    def write(self, name: str, text: str) -> Path:
        path = self.directory / name
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(text)
        tmp.replace(path)
        return path

    def save(self, table: str) -> None:
        """``results.json`` (``complete: false``: more episodes to come) and ``table.md``."""
        self.results["complete"] = False
        self.write(RESULTS, json.dumps(self.results, indent=2) + "\n")
        self.write(TABLE, table)

    def finish(self) -> None:
        """``results.json`` with ``complete: true``: every episode of the run is in ``episodes.jsonl``."""
        self.results["complete"] = True
        # read back from an interrupted run (0: one process, and a merge: its tasks' episodes are this run's own)
        self.results["resumed_episodes"] = 0 if self.adopted else len(self.done)
        self.write(RESULTS, json.dumps(self.results, indent=2) + "\n")


class EpisodeWriter:
    """``on_record`` of one block: each episode's line (``context`` + its record, without the trace) appended to
    ``episodes.jsonl`` and flushed as soon as every earlier job of the block is written (thread safe)."""

    def __init__(self, path: Path, context: dict[str, Any]):
        self.context = context
        self._file = path.open("a")
        self._waiting: dict[int, dict[str, Any]] = {}
        self._next = 0
        self._lock = threading.Lock()

    def __call__(self, position: int, record: dict[str, Any]) -> None:
        with self._lock:
            self._waiting[position] = record
            while self._next in self._waiting:
                r = self._waiting.pop(self._next)
                self._file.write(json.dumps({**self.context, **{k: v for k, v in r.items() if k != "trace"}}) + "\n")
                self._next += 1
            self._file.flush()

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> EpisodeWriter:
        return self

    def __exit__(self, *_: Any) -> None:
        self.close()
