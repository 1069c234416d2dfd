"""``lcla-eval``: lcla policies (lclaa, pela, lcbc) and the privileged expert back in MuJoCo.

Room A (in distribution) and Room B (unseen), under the protocols ``paper`` (the appendix: fixed start,
yaw toward the goal +-0.5 rad) and ``random`` (the main text: a random clear start). Episode i of goal g
resets its env with seed ``seed + i`` and reads a prompt drawn from the room's prompt set with
``numpy.random.default_rng([seed, g, i])``. Writes, under ``output_dir/<suite>/``: ``episodes.jsonl`` (one
line per episode, written as each ends), ``results.json`` (aggregates, parameter counts, inference ms; ``complete``)
and ``table.md`` (ours beside the paper's), beside ``eval_config.json`` (the settings). Every policy, room and flag is
checked before the first episode (``models.eval.checkpoints``); an existing run is never overwritten, and
``--resume=true`` continues it where it stopped (``models.eval.outputs``).

    lcla-eval --policies='[expert,outputs/train/lclaa,outputs/train/pela,outputs/train/lcbc]'
    lcla-eval --policy.path=outputs/train/lclaa --rooms='[room_b]' --protocols='[paper,random]' --rerun=true
    lcla-eval --suite=robustness --policies='[outputs/train/lclaa]'
    lcla-eval --suite=noise
    lcla-eval --policies='[expert,outputs/train/lclaa]' --resume=true     # after a kill: plays the episodes left
    lcla-eval --policies='[expert]' --executor.tasks=72 --executor.type=slurm   # engine tasks, merged (docs/scaling.md)

With ``--executor.tasks`` above 1 or a cluster executor the episodes are played by engine tasks and merged into the
``results.json`` of a one-process run (``models.eval.distributed``).

The settings are ``config.py``; one agent's episodes ``episodes.py``; the suites and their rows ``suites.py``.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from lcla_data.cli import run_cli
from lcla_data.web_viewer import serve_web

from .checkpoints import EXPERT
from .config import EvalPolicyConfig, LclaEvalConfig
from .distributed import run_distributed
from .episodes import evaluate_agent, exact_agent, load_agent
from .jobs import PROTOCOLS, Protocol, make_jobs, protocol_env
from .outputs import Outputs, config_record
from .preflight import check_flags, check_run, uses_engine
from .rerun_log import EvalRecorder
from .suites import SUITES

# lcla-eval's public names (models.results_analysis, models.results, the tests import them from here): its config
# (config.py), one agent's episodes (episodes.py), the suites (suites.py) and the run itself (run_eval, main).
__all__ = [
    "EXPERT",
    "PROTOCOLS",
    "SUITES",
    "EvalPolicyConfig",
    "LclaEvalConfig",
    "Protocol",
    "evaluate_agent",
    "exact_agent",
    "load_agent",
    "main",
    "make_jobs",
    "protocol_env",
    "run_eval",
]

logger = logging.getLogger(__name__)


def run_eval(cfg: LclaEvalConfig) -> dict[str, Any]:
    """Run ``cfg.suite``; returns the aggregate results (also written under ``output_dir/<suite>/``). Everything is
    checked before anything is written: the flags, the output directory (new or empty, or ``resume`` with the
    same settings), every policy, room and goal. ``resume`` on a finished run returns its stored results."""
    check_flags(cfg)
    out = Outputs(Path(cfg.output_dir) / cfg.suite, config_record(cfg), cfg.resume)
    if out.complete:
        logger.info("%s: this run finished already; its stored results (nothing played)", out.directory)
        return out.previous
    if out.done and (cfg.rerun or cfg.web):
        raise ValueError(
            f"rerun: a resumed run records only the episodes it plays, so {out.directory}'s recording "
            "would lose the others; expected --rerun=false --web=false with --resume=true"
        )
    checked = check_run(cfg)
    if uses_engine(cfg):  # engine tasks and their merge (models.eval.distributed)
        return run_distributed(cfg, out, SUITES[cfg.suite]) or {}
    import torch

    torch.set_num_threads(1)  # torch's spinning threads fight llvmpipe's render threads on a few cores
    out.open()
    recorder = None
    if cfg.rerun or cfg.web:
        recorder = EvalRecorder(out.directory / "eval.rrd")
    try:
        results = SUITES[cfg.suite](cfg, out, checked, recorder)
    finally:
        if recorder is not None:
            recorder.close()
    if recorder is not None:
        results["recordings"] = [str(f) for f in recorder.files]
    out.finish()
    logger.info(
        "%s\nwrote %s, %s and %s",
        (out.directory / "table.md").read_text(),
        out.episodes,
        out.directory / "results.json",
        out.directory / "table.md",
    )
    return results


def _eval_command(cfg: LclaEvalConfig) -> None:
    results = run_eval(cfg)
    if cfg.web and results.get("recordings"):
        serve_web([Path(p) for p in results["recordings"]], cfg.web_host, cfg.web_port)


def main(argv: list[str] | None = None) -> None:
    run_cli("eval", LclaEvalConfig, _eval_command, argv)


if __name__ == "__main__":
    main()
