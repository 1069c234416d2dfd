"""``lcla-align-online``: on-policy latent alignment (beyond the paper), DAgger for latents.

The paper aligns LCLAA offline on the expert's own trajectories; once the adapter's first mistakes take it to
states the expert never visited, its latent has nothing to match there. Our expert is privileged and frozen, so
it labels any state: round 0 is the offline policy (``lcla-train``, e.g. ``make results``' LCLAA); each round k
>= 1

1. lets the current policy drive in the training distribution (``online.rooms``: Room A by default, procedural
   rooms allowed, Room B never), beta-mixed with the expert per step (the expert's action with probability
   beta_k = ``beta0 * beta_decay**(k-1)``), and records the frames it sees with the frozen expert's latents
   and actions of the visited states: a LeRobot dataset per round (``recorders.record.record_dataset`` with a
   driver: the same schema and checks as any recording, ``meta/lcla_room.json`` naming the round, beta and the
   checkpoint that drove),
2. augments it (``lcla-augment``, four views per frame),
3. aggregates it with the offline data and every earlier round (LeRobot's ``aggregate_datasets``),
4. retrains from the previous round's weights (``lcla-train --init_from``, ``epochs_per_round``),
5. evaluates the new policy (``lcla-eval``'s main suite, both rooms: Room B stays zero-shot).

Every step of a round is a stage of ``models.results.Stages``: a killed run resumes where it stopped. The round
table (frames added, rollout SR, validation losses, eval SR, minutes) is written to ``output_dir/online.md`` and
``online.json``.
"""

from __future__ import annotations

import json
import logging
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lcla_data import schema
from lcla_data.augment import AugmentConfig, augment_dataset
from lcla_data.cli import run_cli
from lcla_data.dataset import check_dataset, read_frames, write_meta
from lcla_data.files import read_json
from lcla_data.shards import merge_shards
from models.eval.agents import PolicyAgent
from models.eval.evaluate import LclaEvalConfig, run_eval
from models.results import Stages
from models.shipped import EVAL_RESULTS, SHIPPED_POLICIES
from models.train import train
from models.train_config import TrainConfig, TrainDatasetConfig
from recorders.agents import Observation
from recorders.record import RecordConfig, record_dataset
from recorders.sim.config import EnvConfig

logger = logging.getLogger(__name__)


@dataclass
class OnlineConfig:
    """The rounds. Most often changed: ``rounds``, ``frames_per_round``, ``beta0``."""

    rounds: int = 2  # on-policy rounds after the offline round 0
    frames_per_round: int = 4000  # frames the mixed policy drives (and the expert labels) per round
    beta0: float = 0.5  # probability of executing the expert's action in round 1
    beta_decay: float = 0.5  # beta_k = beta0 * beta_decay ** (k - 1)
    rooms: list[str] = field(default_factory=lambda: ["room_a"])  # where the rounds drive (never room_b)
    epochs_per_round: int = 1  # training epochs over the aggregate per round (a warm start)


@dataclass
class AlignOnlineConfig:
    """``lcla-align-online`` settings. Most often changed: ``policy``, ``dataset``, ``output_dir``, ``online.*``."""

    policy: Path = Path("outputs/results/train/lclaa")  # round 0: an lcla-train output directory or pretrained_model
    dataset: Path = Path("outputs/results/room_a_expert_aug")  # the augmented dataset round 0 trained on
    # the embedding caches round 0 trained with (lcla-train --cache_dir; make results: outputs/results/cache):
    # round 1 copies their rows instead of encoding the offline frames again (round k copies round k - 1's)
    dataset_cache: Path | None = Path("outputs/results/cache")
    output_dir: Path = Path("outputs/online")  # rounds, datasets, checkpoints, online.md (resumable)
    online: OnlineConfig = field(default_factory=OnlineConfig)
    env: EnvConfig = field(default_factory=lambda: EnvConfig(start="random", image_size=(128, 128)))  # rollouts
    episodes_per_goal: int = 10  # evaluation after each round (every goal, both rooms)
    protocols: list[str] = field(default_factory=lambda: ["paper", "random"])  # evaluation protocols
    max_goals: int | None = None  # evaluate the first max_goals goals of each room (None: every goal)
    eval_seed: int = 70_000  # evaluation episode i of every goal uses env seed eval_seed + i
    batch_size: int = 64  # training frames per step
    save_every: int | None = 50  # training steps between checkpoints
    seed: int = 1_000_000  # rollout seeds of round k: seed + 100_000 k (never the offline recording's)
    device: str = "cpu"  # torch device of the policy
    progress: bool = True  # progress bars
    # After the rounds: round 0 and the last round evaluated at the main table's size (same code, same seeds)
    final_episodes_per_goal: int = 10  # 0: no final evaluation
    final_protocols: list[str] = field(default_factory=lambda: ["paper", "random"])  # the final evaluation's protocols
    ship: bool = False  # copy the last round to models/policies/checkpoints/lclaa-online (card, eval_results.json)
    # the oracle's on-policy rounds (make results' stages/analysis__oracle_online.json, or
    # models.results_analysis.oracle_online's result): their table goes into online.md beside the image rounds
    oracle_json: Path | None = None
    docs: Path | None = None  # also write online.md here (e.g. docs/online_results.md)


class MixedDriver:
    """The per-step beta mixture of DAgger: the expert's action with probability ``beta``, else the policy's
    (``models.eval.agents.PolicyAgent`` on the rendered frame and the prompt; the policy never reads the
    privileged state). ``executed`` counts who acted."""

    def __init__(self, agent: Any, beta: float, seed: int):
        if not 0.0 <= beta <= 1.0:
            raise ValueError(f"online.beta: expected a probability in [0, 1], found {beta}")
        self.agent, self.beta = agent, beta
        self.rng = np.random.default_rng(seed)
        self.executed = {"expert": 0, "policy": 0}

    def __call__(self, image: np.ndarray, task: str, state: np.ndarray, expert_action: np.ndarray) -> np.ndarray:
        if self.rng.random() < self.beta:
            self.executed["expert"] += 1
            return expert_action
        self.executed["policy"] += 1
        obs = Observation(images=image[None], prompts=[task], states=state[None])
        return np.asarray(self.agent.act(obs), np.float32)[0]


def check(cfg: AlignOnlineConfig) -> None:
    """One-line errors before any heavy import."""
    o = cfg.online
    if o.rounds < 1 or o.frames_per_round < 1 or o.epochs_per_round < 1:
        raise ValueError(
            f"online.rounds, online.frames_per_round and online.epochs_per_round: expected >= 1, found "
            f"{o.rounds}, {o.frames_per_round} and {o.epochs_per_round}"
        )
    if not 0.0 <= o.beta0 <= 1.0 or not 0.0 <= o.beta_decay <= 1.0:
        raise ValueError(
            f"online.beta0 and online.beta_decay: expected values in [0, 1], found {o.beta0} and {o.beta_decay}"
        )
    if not o.rooms or "room_b" in o.rooms:
        raise ValueError(
            f"online.rooms: found {o.rooms}; expected training rooms only (room_a, procedural:<seed>): "
            "Room B is the held-out room"
        )
    if not (Path(cfg.dataset) / "meta" / "info.json").is_file():
        raise ValueError(f"dataset: {cfg.dataset} is not an lcla dataset (no meta/info.json)")


def beta(cfg: AlignOnlineConfig, round_index: int) -> float:
    return cfg.online.beta0 * cfg.online.beta_decay ** (round_index - 1)


def _rollout(cfg: AlignOnlineConfig, k: int, checkpoint: str, root: Path, room: str, frames: int) -> dict[str, Any]:
    agent = PolicyAgent.from_pretrained(checkpoint, device=cfg.device)
    driver = MixedDriver(agent, beta(cfg, k), cfg.seed + 100_000 * k)
    resume = (root / "meta").is_dir() or root.with_name(root.name + ".partial").exists()
    env = EnvConfig(**{**cfg.env.__dict__, "room": room})
    record_dataset(
        RecordConfig(
            root=root,
            repo_id=f"lcla/online_round{k}_{room.replace(':', '_')}",
            num_frames=frames,
            seed=cfg.seed + 100_000 * k,
            env=env,
            progress=cfg.progress,
            resume=resume,
            extra={"online": {"round": k, "beta": beta(cfg, k), "policy": str(checkpoint)}},
        ),
        driver=driver,
    )
    return {"dataset": str(root), "executed": driver.executed, **_outcomes(root)}


def _outcomes(root: Path) -> dict[str, Any]:
    data = read_frames(root, ["episode_index", schema.EPISODE_OUTCOME])
    episodes = np.unique(data["episode_index"])
    outcome = data[schema.EPISODE_OUTCOME].reshape(-1)
    first = [outcome[data["episode_index"] == e][0] for e in episodes]
    return {
        "frames": int(len(outcome)),
        "episodes": int(len(episodes)),
        "rollout_success_rate": float(np.mean([o == schema.OUTCOMES.index("success") for o in first])),
    }


def _aggregate(datasets: list[Path], dst: Path, repo_id: str) -> dict[str, Any]:
    """LeRobot's aggregation of ``datasets`` into ``dst``, with the first one's lcla meta (prompts, room, expert)."""

    if dst.exists():  # a killed aggregation: redone, never read half-written
        shutil.rmtree(dst)
    tmp = dst.with_name(dst.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    merge_shards(list(datasets), tmp, repo_id)
    for name in (schema.PROMPTS_META, schema.ROOM_META):
        meta = json.loads((datasets[0] / name).read_text())
        if name == schema.ROOM_META:
            meta["online_aggregate"] = [str(d) for d in datasets]
        write_meta(tmp, name, meta)
    check_dataset(tmp)
    tmp.rename(dst)
    info = json.loads((dst / "meta" / "info.json").read_text())
    return {"dataset": str(dst), "frames": info["total_frames"], "episodes": info["total_episodes"]}


def _train_round(cfg: AlignOnlineConfig, k: int, dataset: str, start: str) -> dict[str, Any]:
    """Round ``k``'s training on its aggregate from ``start``'s weights; the aggregate's first episodes are round
    ``k - 1``'s aggregate (round 1: the offline dataset), so its caches start from that round's."""
    import os

    import torch

    torch.set_num_threads(os.cpu_count() or 1)
    out = Path(cfg.output_dir) / f"round{k}" / "train"
    resume = (out / "checkpoints" / "last").exists()
    if not resume and out.exists():
        shutil.rmtree(out)
    prefix = cfg.dataset_cache if k == 1 else Path(cfg.output_dir) / f"round{k - 1}" / "cache"
    train_cfg = TrainConfig(
        dataset=TrainDatasetConfig(root=Path(dataset)),
        output_dir=out,
        epochs=cfg.online.epochs_per_round,
        batch_size=cfg.batch_size,
        num_workers=0,
        cache_dir=Path(cfg.output_dir) / f"round{k}" / "cache",
        seed=k,
        progress=cfg.progress,
        cache_prefix_dir=prefix,
        save_every=cfg.save_every,
        resume=resume,
        init_from=None if resume else Path(start),
    )
    validation = train(train_cfg, [])
    return {"checkpoint": str(out / "checkpoints" / "last" / "pretrained_model"), "validation": validation}


def _evaluate(
    cfg: AlignOnlineConfig,
    name: str,
    checkpoint: str,
    episodes_per_goal: int | None = None,
    protocols: list[str] | None = None,
) -> dict[str, Any]:
    out = Path(cfg.output_dir) / "eval" / name
    if out.exists():  # a killed evaluation: redone
        shutil.rmtree(out)
    eval_cfg = LclaEvalConfig(
        policies=[checkpoint],
        episodes_per_goal=episodes_per_goal or cfg.episodes_per_goal,
        protocols=list(protocols or cfg.protocols),
        seed=cfg.eval_seed,
        output_dir=out,
        max_goals=cfg.max_goals,
        progress=cfg.progress,
        env=EnvConfig(
            domain_randomization=False, image_size=tuple(cfg.env.image_size), episode_seconds=cfg.env.episode_seconds
        ),
    )
    eval_cfg.policy.device = cfg.device
    results = run_eval(eval_cfg)
    return {
        "results": str(out / "main" / "results.json"),
        "summary": {p: next(iter(rows.values())) for p, rows in results["protocols"].items()},
    }


def _resolve(policy: Path) -> str:
    path = Path(policy)
    for candidate in (path, path / "pretrained_model", path / "checkpoints" / "last" / "pretrained_model"):
        if (candidate / "config.json").is_file():
            return str(candidate.resolve())
    raise ValueError(
        f"policy: {policy} holds no policy checkpoint (config.json); expected an lcla-train output "
        "directory or its pretrained_model"
    )


def _one_round(
    cfg: AlignOnlineConfig,
    stages: Stages,
    k: int,
    checkpoint: str,
    augmented: list[Path],
    base: dict[str, Any],
    eval_config: dict[str, Any],
) -> dict[str, Any]:
    """Round ``k`` (rollout, augment, aggregate into ``augmented``, train from ``checkpoint``, evaluate): its row."""
    out = Path(cfg.output_dir)
    per_room = max(1, cfg.online.frames_per_round // len(cfg.online.rooms))
    rollouts = []
    for room in cfg.online.rooms:
        root = out / f"round{k}" / f"visited_{room.replace(':', '_')}"
        rollouts.append(
            stages.run(
                f"round{k}/rollout/{room}",
                {**base, "round": k, "checkpoint": checkpoint},
                lambda r=room, p=root: _rollout(cfg, k, checkpoint, p, r, per_room),
            )
        )
        visited = rollouts[-1]["dataset"]
        augmented.append(
            Path(
                stages.run(f"round{k}/augment/{room}", {"dataset": visited}, lambda d=visited: _augment(d))["augmented"]
            )
        )
    aggregate = stages.run(
        f"round{k}/aggregate",
        {"datasets": [str(d) for d in augmented]},
        lambda: _aggregate(list(augmented), out / f"round{k}" / "aggregate", f"lcla/online_round{k}_aggregate"),
    )
    trained = stages.run(
        f"round{k}/train",
        {**base, "round": k, "aggregate": aggregate, "start": checkpoint},
        lambda: _train_round(cfg, k, aggregate["dataset"], checkpoint),
    )
    evaluated = stages.run(
        f"eval/round{k}",
        {**eval_config, "checkpoint": trained["checkpoint"]},
        lambda: _evaluate(cfg, f"round{k}", trained["checkpoint"]),
    )
    rollout_sr = float(
        np.average([r["rollout_success_rate"] for r in rollouts], weights=[r["episodes"] for r in rollouts])
    )
    minutes = sum(v for n, v in stages.seconds.items() if n.startswith(f"round{k}/") or n == f"eval/round{k}") / 60
    return {
        "round": k,
        "beta": beta(cfg, k),
        "frames_added": sum(r["frames"] for r in rollouts),
        "aggregate_frames": aggregate["frames"],
        "rollout_success_rate": rollout_sr,
        "validation": trained["validation"],
        "checkpoint": trained["checkpoint"],
        "eval": evaluated["summary"],
        "minutes": minutes,
    }


def run_online(cfg: AlignOnlineConfig) -> dict[str, Any]:
    """Round 0 (evaluated), then ``cfg.online.rounds`` on-policy rounds; returns the round table."""
    check(cfg)
    out = Path(cfg.output_dir)
    stages = Stages(out / "stages")
    checkpoint = _resolve(cfg.policy)
    # Every round's stages check this; ``online.rounds`` is left out so that more rounds extend a finished run.
    online = {k: v for k, v in cfg.online.__dict__.items() if k != "rounds"}
    base = {
        "policy": checkpoint,
        "dataset": str(Path(cfg.dataset).resolve()),
        "env": cfg.env.__dict__,
        "online": online,
        "seed": cfg.seed,
    }
    eval_config = {
        "episodes_per_goal": cfg.episodes_per_goal,
        "protocols": list(cfg.protocols),
        "seed": cfg.eval_seed,
        "max_goals": cfg.max_goals,
        "env": cfg.env.__dict__,
    }
    rounds = [
        {
            "round": 0,
            "beta": None,
            "frames_added": 0,
            "checkpoint": checkpoint,
            "eval": stages.run(
                "eval/round0", {**eval_config, "checkpoint": checkpoint}, lambda: _evaluate(cfg, "round0", checkpoint)
            )["summary"],
        }
    ]
    augmented = [Path(cfg.dataset)]
    for k in range(1, cfg.online.rounds + 1):
        rounds.append(_one_round(cfg, stages, k, rounds[-1]["checkpoint"], augmented, base, eval_config))
    finals = {}
    if cfg.final_episodes_per_goal:
        final_config = {
            **eval_config,
            "episodes_per_goal": cfg.final_episodes_per_goal,
            "protocols": list(cfg.final_protocols),
        }
        for row in (rounds[0], rounds[-1]) if len(rounds) > 1 else rounds[:1]:
            name = f"final/round{row['round']}"
            finals[row["round"]] = stages.run(
                f"eval/{name}",
                {**final_config, "checkpoint": row["checkpoint"]},
                lambda n=name, c=row["checkpoint"]: _evaluate(
                    cfg, n.replace("/", "_"), c, cfg.final_episodes_per_goal, cfg.final_protocols
                ),
            )
    table = round_table(rounds) + (final_table(rounds, finals, stages) if finals else "")
    if cfg.oracle_json is not None:
        table += oracle_table(read_json(Path(cfg.oracle_json), "oracle_online result (JSON)"))
    (out / "online.json").write_text(
        json.dumps({"rounds": rounds, "final": finals, "config": base}, indent=2, default=str) + "\n"
    )
    (out / "online.md").write_text(table)
    if cfg.docs is not None:
        Path(cfg.docs).write_text(
            f"# On-policy alignment: measured\n\nGenerated by `lcla-align-online` "
            f"(`docs/online.md` says how) from the run in `{out}`.\n\n{table}"
        )
    logger.info("on-policy alignment rounds:\n%s\nwrote %s", table, out / "online.md")
    shipped = ship_online(rounds[-1], finals[rounds[-1]["round"]], table) if cfg.ship and finals else None
    return {"rounds": rounds, "table": table, "final": finals, "shipped": shipped}


def final_table(rounds: list[dict[str, Any]], finals: dict[int, dict[str, Any]], stages: Stages) -> str:
    """Markdown: offline round 0 and the last round at the main table's size (SR, SPL, collisions per room and
    protocol), with the frames each was trained on and the minutes the rounds took."""
    lines = [
        "",
        "| policy | protocol | A SR (%) | A SPL | A coll. (%) | B SR (%) | B SPL | B coll. (%) | episodes |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for k, final in finals.items():
        label = "offline LCLA (round 0)" if k == 0 else f"LCLA-online (round {k})"
        for protocol, row in final["summary"].items():
            a, b = row["room_a"], row["room_b"]
            lines.append(
                f"| {label} | {protocol} | {100 * a['success_rate']:.1f} | {a['spl']:.3f} | "
                f"{100 * a['collision_rate']:.1f} | {100 * b['success_rate']:.1f} | {b['spl']:.3f} | "
                f"{100 * b['collision_rate']:.1f} | {a['episodes']} + {b['episodes']} |"
            )
    minutes = sum(row.get("minutes", 0.0) for row in rounds)
    added = sum(row.get("frames_added", 0) for row in rounds)
    lines += [
        "",
        f"On-policy compute: {len(rounds) - 1} rounds, {added} frames driven and labelled, {minutes:.0f} min "
        "(rollouts, augmentation, aggregation, caches, training and each round's small evaluation); "
        f"final evaluations {sum(stages.seconds.get(f'eval/final/round{k}', 0.0) for k in finals) / 60:.0f} min.",
    ]
    return "\n".join(lines) + "\n"


def oracle_table(found: dict[str, Any]) -> str:
    """Markdown: the oracle's (privileged state -> z MLP) offline round 0 and on-policy rounds, SR / collisions per
    room and protocol (``models.results_analysis.oracle_online``'s result, bare or as a stage marker)."""
    found = found.get("result", found)
    rounds = found["rounds"]
    protocols = list(rounds[0]["sr"])
    head = " | ".join(f"SR A / B (%), {p} | coll. A / B (%), {p}" for p in protocols)
    lines = [
        "",
        "**The same rounds on the oracle input** (an MLP from the privileged state to z, "
        f"{found['parameters'] / 1e6:.2f} M parameters, the alignment loss; no images: perception is perfect)",
        "",
        f"| round | beta | aggregate states | rollout SR (%) | train latent cosine | {head} |",
        "|---" * (5 + 2 * len(protocols)) + "|",
    ]
    for row in rounds:
        cells = [
            str(row["round"]),
            "offline" if row["beta"] is None else f"{row['beta']:g}",
            str(row["aggregate_frames"]),
            "--" if row.get("rollout_success_rate") is None else f"{100 * row['rollout_success_rate']:.1f}",
            f"{row['train_latent_cosine']:.3f}",
        ]
        for p in protocols:
            a, b = row["sr"][p]["room_a"], row["sr"][p]["room_b"]
            cells += [
                f"{100 * a['success_rate']:.1f} / {100 * b['success_rate']:.1f}",
                f"{100 * a['collision_rate']:.1f} / {100 * b['collision_rate']:.1f}",
            ]
        lines.append("| " + " | ".join(cells) + " |")
    episodes = rounds[0]["sr"][protocols[0]]["room_a"]["episodes"]
    return "\n".join(lines) + f"\n\n({episodes} Room A episodes per protocol and round.)\n"


SHIPPED_NAME = "lclaa-online"


def ship_online(last: dict[str, Any], final: dict[str, Any], table: str, destination: Path | None = None) -> Path:
    """Copy the last round's ``pretrained_model`` to ``models/policies/checkpoints/lclaa-online`` (backbone and
    expert by their shipped names), with ``eval_results.json`` (its final evaluation, keyed ``lclaa-online``) and a
    card whose ``model-index`` is that evaluation, the round table appended."""
    from hub_cards import write_cards  # lazy: upward (UPWARD_EXCEPTIONS)

    target = (destination or SHIPPED_POLICIES) / SHIPPED_NAME
    tmp = target.with_name(f".tmp-{target.name}")
    if tmp.exists():
        shutil.rmtree(tmp)
    shutil.copytree(Path(last["checkpoint"]).resolve(), tmp)
    config = json.loads((tmp / "config.json").read_text())
    for key, shipped in (("backbone", "lcla-tiny"), ("expert_path", "v5")):  # shipped names, hashes kept
        if Path(str(config.get(key, ""))).name == shipped:
            config[key] = shipped
    (tmp / "config.json").write_text(json.dumps(config, indent=4) + "\n")
    results = json.loads(Path(final["results"]).read_text())
    source = str(target.resolve())
    protocols = {
        p: {SHIPPED_NAME: {**next(iter(rows.values())), "source": source, "label": "LCLA-online"}}
        for p, rows in results["protocols"].items()
    }
    (tmp / EVAL_RESULTS).write_text(
        json.dumps(
            {
                "protocols": protocols,
                "episodes_per_goal": results["episodes_per_goal"],
                "seed": results["seed"],
                "complete": True,
                "source": f"lcla-align-online, round {last['round']} (docs/online.md)",
            },
            indent=2,
        )
        + "\n"
    )
    if target.exists():
        shutil.rmtree(target)
    tmp.rename(target)
    write_cards(policies=[target], eval_json=target / EVAL_RESULTS)
    card = target / "README.md"
    card.write_text(
        card.read_text() + "\n## On-policy alignment (lcla-align-online)\n\nThe offline LCLAA of "
        "`make results`, aligned on its own beta-mixed rollouts in Room A, labelled by the frozen expert "
        "(never Room B), round by round:\n\n" + table
    )
    logger.info("shipped %s", target)
    return target


def _augment(dataset: str) -> dict[str, Any]:
    dst = Path(dataset).with_name(Path(dataset).name + "_aug")
    if dst.exists():
        shutil.rmtree(dst)
    return {"augmented": str(augment_dataset(AugmentConfig(src=Path(dataset), dst=dst, progress=False)))}


def round_table(rounds: list[dict[str, Any]]) -> str:
    """Markdown: one row per round (the card's and docs/results.md's round table)."""

    def sr(row: dict[str, Any], protocol: str, room: str) -> str:
        m = row["eval"].get(protocol, {}).get(room)
        return f"{100 * m['success_rate']:.1f}" if m else "--"

    protocols = list(rounds[0]["eval"])
    head = " | ".join(f"SR A / B (%), {p}" for p in protocols)
    lines = [
        f"| round | beta | frames added | aggregate frames | rollout SR (%) | val latent cosine | {head} | minutes |",
        "|---" * (7 + len(protocols)) + "|",
    ]
    for row in rounds:
        val = row.get("validation") or {}
        rollout = row.get("rollout_success_rate")
        cells = [
            str(row["round"]),
            "offline" if row["beta"] is None else f"{row['beta']:.3g}",
            str(row["frames_added"]),
            str(row.get("aggregate_frames", "--")),
            "--" if rollout is None else f"{100 * rollout:.1f}",
            f"{val['latent_cosine']:.3f}" if "latent_cosine" in val else "--",
            *(f"{sr(row, p, 'room_a')} / {sr(row, p, 'room_b')}" for p in protocols),
            f"{row.get('minutes', 0.0):.1f}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    run_cli("align-online", AlignOnlineConfig, run_online, argv)


if __name__ == "__main__":
    main()
