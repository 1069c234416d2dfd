"""What ``lcla-eval`` checks before its first episode and before it writes anything: the flags alone
(``check_flags``: no setting a suite would silently override), then every policy path
(``models.eval.checkpoints.check_policy``), room and goal (``check_run``)."""

from __future__ import annotations

import logging
from typing import Any

from lcla_data.cli import check_choices
from recorders.sim.config import EnvConfig

from .checkpoints import CheckedPolicy, check_expert_world, check_policy, is_expert
from .jobs import PROTOCOLS, make_jobs

logger = logging.getLogger(__name__)

ROOM_B_SUITES = ("latent-dim", "backbones", "robustness")  # suites that evaluate in Room B only


def policy_paths(cfg: Any) -> list[str]:
    return list(cfg.policies) or [cfg.policy.path]


def uses_engine(cfg: Any) -> bool:
    """Whether ``cfg`` runs as engine tasks (more than one task, a cluster executor, or pinned tasks) rather than in
    this process (``models.eval.distributed``)."""
    return cfg.executor.type != "local" or (cfg.executor.tasks or 1) > 1 or cfg.executor.pin


def check_flags(cfg: Any) -> None:
    """The flags alone (no file read): choices, counts, and no setting the suites would silently override."""
    check_choices(cfg)
    cfg.executor.validate()
    if uses_engine(cfg) and cfg.suite == "noise":
        raise ValueError(
            f"executor: found {cfg.executor.type} with {cfg.executor.tasks} task(s); the noise suite "
            "draws its latent noise call by call over a whole block, so its episodes cannot be split "
            "between "
            "tasks: expected the default local executor with one task"
        )
    if uses_engine(cfg) and (cfg.rerun or cfg.web):
        raise ValueError(
            "rerun: the Rerun recording is written by one process; expected --rerun=false --web=false "
            "with --executor.tasks > 1 or a cluster executor"
        )
    for p in cfg.protocols:
        if p not in PROTOCOLS:
            raise ValueError(f"protocols: expected entries of {list(PROTOCOLS)}, found {p!r}")
    if cfg.episodes_per_goal < 1 or cfg.num_envs < 1 or cfg.workers < 1:
        raise ValueError(
            f"episodes_per_goal, num_envs and workers: expected >= 1, found {cfg.episodes_per_goal}, "
            f"{cfg.num_envs} and {cfg.workers}"
        )
    default = EnvConfig()
    if cfg.env.room != default.room:
        raise ValueError(
            f"env.room: found {cfg.env.room!r}, which lcla-eval would ignore (it plays the rooms of "
            f"--rooms); expected --rooms='[{cfg.env.room}]' instead of --env.room"
        )
    if cfg.env.start != default.start:
        raise ValueError(
            f"env.start: found {cfg.env.start!r}, which lcla-eval would ignore (--protocols sets it: "
            "paper = fixed, random = random); expected --protocols instead of --env.start"
        )
    if cfg.env.start_yaw != default.start_yaw and "paper" in cfg.protocols:
        raise ValueError(
            f"env.start_yaw: found {cfg.env.start_yaw!r}, which the paper protocol overrides (yaw "
            "toward the goal); expected it with --protocols='[random]' only"
        )
    if cfg.suite in ROOM_B_SUITES and list(cfg.rooms) != type(cfg)().rooms:
        raise ValueError(
            f"rooms: found {list(cfg.rooms)}, but the {cfg.suite} suite evaluates in room_b only; expected no --rooms"
        )
    paths = policy_paths(cfg)
    if len(set(paths)) != len(paths):
        raise ValueError(
            f"policies: {sorted({p for p in paths if paths.count(p) > 1})} given more than once; "
            "expected each policy once"
        )
    if cfg.suite == "noise" and (len(policy_paths(cfg)) != 1 or not is_expert(policy_paths(cfg)[0])):
        raise ValueError(
            f"policies: found {policy_paths(cfg)}; expected one expert (expert or expert:<dir>): the "
            "noise suite perturbs the expert's latent"
        )


def check_run(cfg: Any) -> dict[str, CheckedPolicy]:
    """Every policy path (``check_policy``), room and goal of ``cfg`` checked before the first episode:
    ``{path: CheckedPolicy}``. The backbones and robustness suites skip a checkpoint or backbone absent from
    disk (logged); a present one that fails its checks ends the run like any other."""
    checked: dict[str, CheckedPolicy] = {}
    for path in policy_paths(cfg):
        try:
            checked[path] = check_policy(path, cfg.policy.device, cfg.policy.backbone)
        except FileNotFoundError as exc:
            if cfg.suite not in ("backbones", "robustness"):
                raise
            logger.warning("skipping %s: %s", path, " ".join(str(exc).split()))
    if not checked:
        raise FileNotFoundError(f"policies: none of {policy_paths(cfg)} is on disk; expected at least one checkpoint")
    for c in checked.values():
        if c.kind in ("expert", "lcla"):  # only in the (lcla: its expert's) world: physics, observation flags
            check_expert_world(c, cfg.env)
        if cfg.policy.backbone and c.kind != "lcla":
            raise ValueError(
                f"policy.backbone: {c.path} is {
                    'an expert' if c.kind == 'expert' else 'a stock LeRobot policy'
                } and keeps its own inputs; expected --policy.backbone with lcla checkpoints only"
            )
        if cfg.suite == "latent-dim" and c.kind != "lcla":
            raise ValueError(f"policies: {c.path!r} is not an LCLAA checkpoint; the latent-dim suite compares d_z")
    for room in ["room_b"] if cfg.suite in ROOM_B_SUITES else cfg.rooms:
        make_jobs(room, cfg.episodes_per_goal, cfg.seed, cfg.goals, cfg.max_goals)  # the room loads, the goals exist
    return checked
