"""``lcla-demo --preset=results`` (``make results``): the paper's main table measured at a scale two CPU cores
finish, resumable stage by stage, written to ``docs/results.md`` from what it measured.

Stages, each recorded in ``output_dir/stages/<name>.json`` (its config, its result and its seconds) once it has
finished, and skipped on a rerun after checking that the stored config equals this run's (a mismatch stops
with one line naming the stage and the first differing field, instead of mixing two runs):

1. ``record``: the default expert drives ``frames`` frames of Room A, random starts (``lcla-record``; a killed
   recording resumes with ``--resume``: committed episodes kept, the partial one dropped),
2. ``augment``: four augmented views per frame (``lcla-augment``; a killed run is redone: minutes),
3. ``train/<policy>``: LCLAA, PELA and LCBC (``lcla-train`` from the embedding cache, a checkpoint every
   ``save_every`` steps; a killed training continues from its last checkpoint and ends with the weights of
   an uninterrupted one, ``models.train``),
4. ``eval/<policy>``: each policy and the expert in Room A and Room B, both start protocols, every goal,
   ``episodes_per_goal`` episodes at seeds ``eval_seed + i`` (never a recording seed: those run from ``seed``
   up by one per episode, a few hundred),
5. ``report``: ``results.md`` (main table beside the paper's, per-goal tables, curves, stage times, machine,
   command) in ``output_dir`` and, with ``--docs``, ``docs/results.md`` and its curve PNG.
"""

from __future__ import annotations

import json
import logging
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lcla_data.augment import AugmentConfig, augment_dataset
from models import results_analysis as gap
from models.eval.evaluate import LclaEvalConfig, run_eval
from models.policy_types import DEFAULT_BACKBONE
from models.results_report import commit, machine, write_report
from models.shipped import EVAL_RESULTS, SHIPPED_POLICIES
from models.train import train
from models.train_config import TrainConfig, TrainDatasetConfig
from recorders.record import RecordConfig, record_dataset
from recorders.sim.config import V0_WORLD, EnvConfig

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Preset:
    """The scale of one ``lcla-demo`` preset."""

    frames: int  # frames recorded in Room A
    epochs: int  # training epochs per policy
    episodes_per_goal: int  # evaluation episodes per goal, room and protocol
    max_goals: int | None  # evaluate the first max_goals goals of each room (None: every goal)
    protocols: tuple[str, ...]  # evaluation start protocols
    image_size: tuple[int, int]  # camera (height, width)
    # --policy.<field> flags per policy type (the widths the preset trains at)
    policy_args: dict[str, tuple[str, ...]] = field(default_factory=dict)


# The results preset's adapter widths: the paper's H = 512 is sized for SigLIP2's 768-d, 196-patch tokens;
# lcla-tiny gives 128-d tokens and 49 patches, and LCLAA's step costs about H^2 (3.4 s at 512, DESIGN.md), so
# H = 256 (2.96 M adapter parameters) is what two cores train several epochs of 16k frames with.
# LCBC shares LCLAA's encoder (its ablation), so it trains at the same H.
RESULTS_WIDTHS = {
    "lclaa": ("--hidden_dim=256", "--score_hidden_dim=256"),
    "lcbc": ("--hidden_dim=256", "--score_hidden_dim=256"),
}

PRESETS = {
    "demo": Preset(3000, 1, 1, 6, ("paper",), (128, 128)),
    "paper": Preset(52000, 10, 30, None, ("paper", "random"), (224, 224)),
    "results": Preset(16000, 3, 10, None, ("paper", "random"), (128, 128), RESULTS_WIDTHS),
}


class StageMismatch(ValueError):
    """A finished stage's stored config differs from this run's."""


def _first_difference(stored: Any, now: Any, path: str = "") -> str | None:
    if isinstance(stored, dict) and isinstance(now, dict):
        for key in sorted(set(stored) | set(now)):
            diff = _first_difference(stored.get(key), now.get(key), f"{path}.{key}" if path else key)
            if diff:
                return diff
        return None
    return None if stored == now else f"{path or 'config'}: stored {stored!r}, now {now!r}"


class Stages:
    """Finished stages under ``directory`` (one JSON each, written whole: temp file, then rename)."""

    def __init__(self, directory: Path):
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.seconds: dict[str, float] = {}
        self.skipped: list[str] = []

    def marker(self, name: str) -> Path:
        return self.dir / f"{name.replace('/', '__')}.json"

    def done(self, name: str) -> dict[str, Any] | None:
        path = self.marker(name)
        return json.loads(path.read_text()) if path.is_file() else None

    def run(self, name: str, config: dict[str, Any], fn: Callable[[], Any]) -> Any:
        """``fn()``'s result, from the marker when ``name`` finished with this ``config``, else by running it."""
        config = json.loads(json.dumps(config, default=str))
        stored = self.done(name)
        if stored is not None:
            diff = _first_difference(stored["config"], config)
            if diff:
                raise StageMismatch(
                    f"{self.marker(name)}: stage {name!r} finished with another config ({diff}); "
                    "use another --output_dir, or delete the stage's marker and outputs to redo it"
                )
            logger.info("stage %s: finished earlier (%.0f s), skipped", name, stored["seconds"])
            self.seconds[name] = stored["seconds"]
            self.skipped.append(name)
            return stored["result"]
        t0 = time.perf_counter()
        result = fn()
        seconds = time.perf_counter() - t0
        path = self.marker(name)
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(
            json.dumps({"config": config, "result": result, "seconds": seconds}, indent=2, default=str) + "\n"
        )
        tmp.replace(path)
        self.seconds[name] = seconds
        logger.info("stage %s: done in %.0f s", name, seconds)
        return result


def _record(
    out: Path,
    preset: Preset,
    cfg: Any,
    name: str = "room_a_expert",
    expert: str | None = None,
    world: dict | None = None,
) -> dict[str, Any]:
    """``preset.frames`` frames of Room A, random starts, driven by ``expert`` (None: the default) in ``world``
    (EnvConfig fields, e.g. ``V0_WORLD`` for expert v1), into ``out/name``."""

    root = out / name
    resume = (root / "meta").is_dir() or root.with_name(root.name + ".partial").exists()
    dataset = record_dataset(
        RecordConfig(
            root=root,
            repo_id=f"lcla/results_{name}",
            num_frames=preset.frames,
            seed=cfg.seed,
            expert=expert,
            env=EnvConfig(start="random", image_size=preset.image_size, **(world or {})),
            progress=cfg.progress,
            resume=resume,
        )
    )
    info = json.loads((Path(dataset) / "meta" / "info.json").read_text())
    return {"dataset": str(dataset), "frames": info["total_frames"], "episodes": info["total_episodes"]}


def _augment(out: Path, recorded: dict[str, Any], cfg: Any) -> dict[str, Any]:
    dst = Path(recorded["dataset"]).with_name(Path(recorded["dataset"]).name + "_aug")
    if dst.exists():  # a killed augmentation: redone (minutes), never read half-written
        shutil.rmtree(dst)
    return {
        "augmented": str(
            augment_dataset(AugmentConfig(src=Path(recorded["dataset"]), dst=dst, seed=cfg.seed, progress=cfg.progress))
        )
    }


def _train(
    out: Path,
    policy_type: str,
    augmented: str,
    backbone: str,
    preset: Preset,
    cfg: Any,
    name: str | None = None,
    train_fraction: float = 1.0,
    expert: str | None = None,
) -> dict[str, Any]:
    """One ``lcla-train`` run into ``out/train/<name>`` (resumed from its last checkpoint); ``expert``: the frozen
    expert whose latents and head the policy uses (None: the default; it must be the dataset's)."""
    import os
    from dataclasses import replace

    import torch

    # The recording (and every evaluation) set torch to one thread in this process; training uses every core.
    torch.set_num_threads(os.cpu_count() or 1)
    train_dir = out / "train" / (name or policy_type)
    resume = (train_dir / "checkpoints" / "last").exists()
    if not resume and train_dir.exists():  # started but killed before its first checkpoint: nothing to keep
        shutil.rmtree(train_dir)
    train_cfg = TrainConfig(
        dataset=TrainDatasetConfig(root=Path(augmented), train_fraction=train_fraction),
        output_dir=train_dir,
        epochs=cfg.epochs or preset.epochs,
        steps=cfg.steps,
        batch_size=cfg.batch_size,
        num_workers=0,
        cache_dir=out / ("cache" if expert is None else f"cache_{expert}"),  # one cache directory per dataset
        seed=cfg.seed,
        progress=cfg.progress,
        save_every=cfg.save_every,
        resume=resume,
    )
    train_cfg.policy = replace(train_cfg.policy, type=policy_type)
    policy_args = [f"--backbone={backbone}", *preset.policy_args.get(policy_type, ())]
    if expert:
        policy_args.append(f"--expert_path={expert}")
    validation = train(train_cfg, policy_args if not resume else [])
    return {
        "checkpoint": str(train_dir / "checkpoints" / "last" / "pretrained_model"),
        "validation": validation,
        "train_dir": str(train_dir),
    }


def eval_config(
    out: Path,
    name: str,
    path: str | list[str],
    preset: Preset,
    cfg: Any,
    episodes_per_goal: int | None = None,
    suite: str = "main",
    world: dict | None = None,
) -> Any:
    """The ``lcla-eval`` config of one evaluation stage (the Room-B suites choose their room themselves); ``world``:
    EnvConfig fields of another world than the default (``V0_WORLD`` for expert v1 and the policies aligned to it)."""

    eval_cfg = LclaEvalConfig(
        suite=suite,
        policies=[path] if isinstance(path, str) else list(path),
        episodes_per_goal=episodes_per_goal or cfg.episodes_per_goal or preset.episodes_per_goal,
        max_goals=cfg.max_goals or preset.max_goals,
        protocols=list(cfg.protocols or preset.protocols),
        seed=cfg.eval_seed,
        num_envs=cfg.num_envs,
        env=EnvConfig(domain_randomization=False, image_size=preset.image_size, **(world or {})),
        output_dir=out / "eval" / name,
        progress=cfg.progress,
        resume=True,
    )  # a killed stage continues
    eval_cfg.policy.device = cfg.device
    return eval_cfg


def _evaluate(
    out: Path,
    name: str,
    path: str | list[str],
    preset: Preset,
    cfg: Any,
    episodes_per_goal: int | None = None,
    suite: str = "main",
    world: dict | None = None,
) -> dict[str, Any]:
    eval_cfg = eval_config(out, name, path, preset, cfg, episodes_per_goal, suite, world)
    run_eval(eval_cfg)
    return {
        "results": str(out / "eval" / name / suite / "results.json"),
        "episodes": str(out / "eval" / name / suite / "episodes.jsonl"),
        "table": str(out / "eval" / name / suite / "table.md"),
    }


def resolve_backbone(cfg: Any, out: Path) -> tuple[str, str]:
    """(backbone id or directory, a one-line description) per the module docstring."""
    from models.backbones.base import BackboneError  # lazy: torch
    from models.backbones.loading import resolve_snapshot  # lazy: torch

    if cfg.backbone:
        return cfg.backbone, f"backbone {cfg.backbone}"
    try:
        return str(resolve_snapshot(DEFAULT_BACKBONE)), f"the shipped {DEFAULT_BACKBONE}"
    except (BackboneError, OSError):
        from models.backbones import save_tiny_backbone  # lazy: torch

        directory = out / "backbone_tiny_untrained"
        if not (directory / "config.json").is_file():
            save_tiny_backbone(directory, "siglip", image_size=32, patch_size=8, hidden_size=64, num_layers=2)
        return str(directory), (
            f"{DEFAULT_BACKBONE} is not on disk: a tiny UNTRAINED SigLIP ({directory}); "
            "its SR/SPL show the pipeline, not the paper's numbers"
        )


def _analyse(
    out: Path,
    stages: Stages,
    cfg: Any,
    preset: Preset,
    recorded: dict[str, Any],
    augmented: str,
    backbone: str,
    trained: dict[str, dict[str, Any]],
) -> dict[str, Any]:
    """The gap measurements of ``models.results_analysis``, each a stage (a few episodes per goal each)."""

    protocols = list(cfg.protocols or preset.protocols)
    episodes = cfg.analysis_episodes_per_goal
    common = {"episodes_per_goal": episodes, "protocols": protocols, "seed": cfg.eval_seed}
    found: dict[str, Any] = {}
    found["hint"] = stages.run(
        "analysis/hint",
        {**common, "dataset": recorded["dataset"]},
        lambda: gap.hint_sensitivity(recorded["dataset"], out, episodes, protocols, cfg.eval_seed, cfg.progress),
    )
    validation = {k: v["validation"] for k, v in trained.items()}
    found["latent_noise"] = stages.run(
        "analysis/latent_noise",
        {**common, "validation": validation},
        lambda: gap.latent_noise(validation, out, episodes, protocols, cfg.eval_seed, cfg.progress),
    )
    epochs = cfg.epochs or preset.epochs
    found["oracle"] = stages.run(
        "analysis/oracle",
        {**common, "dataset": recorded["dataset"], "epochs": epochs},
        lambda: gap.oracle(
            recorded["dataset"], out, epochs, cfg.batch_size, episodes, protocols, cfg.eval_seed, cfg.progress
        ),
    )
    if cfg.oracle_rounds:
        found["oracle_online"] = stages.run(
            "analysis/oracle_online",
            {**common, "dataset": recorded["dataset"], "epochs": epochs, "rounds": cfg.oracle_rounds},
            lambda: gap.oracle_online(
                recorded["dataset"],
                out,
                epochs,
                cfg.batch_size,
                episodes,
                protocols,
                cfg.eval_seed,
                rounds=cfg.oracle_rounds,
                progress=cfg.progress,
            ),
        )
    if "lclaa" in trained:
        scale = {}
        for fraction in cfg.scale_fractions:
            name = f"lclaa_frac{fraction:g}"
            config = {
                "augmented": augmented,
                "epochs": epochs,
                "fraction": fraction,
                "seed": cfg.seed,
                "policy_args": list(preset.policy_args.get("lclaa", ())),
            }
            result = stages.run(
                f"train/{name}",
                config,
                lambda n=name, f=fraction: _train(
                    out, "lclaa", augmented, backbone, preset, cfg, name=n, train_fraction=f
                ),
            )
            scale[str(fraction)] = stages.run(
                f"eval/{name}",
                {**common, "checkpoint": result["checkpoint"]},
                lambda n=name, c=result["checkpoint"]: _evaluate(out, n, c, preset, cfg, episodes_per_goal=episodes),
            )
        found["scale"] = scale
    if cfg.expert_v1_control and "lclaa" in trained:
        found["expert_v1"] = _expert_v1_control(out, stages, cfg, preset, backbone, common)
    return found


def _expert_v1_control(
    out: Path, stages: Stages, cfg: Any, preset: Preset, backbone: str, common: dict[str, Any]
) -> dict[str, Any]:
    """Part 2's control: the same recording, augmentation and LCLAA training with expert v1 (the appendix's expert,
    no pursuit hint) in its own world (``V0_WORLD``), then LCLAA and expert v1 evaluated there. If the hint is what
    pixels cannot tell, LCLAA gets closer to v1 than it gets to v5."""

    world = dict(V0_WORLD)
    recorded = stages.run(
        "control/record",
        {"frames": preset.frames, "seed": cfg.seed, "image_size": preset.image_size, "expert": "v1", "world": world},
        lambda: _record(out, preset, cfg, name="room_a_expert_v1", expert="v1", world=world),
    )
    augmented = stages.run(
        "control/augment", {"dataset": recorded, "seed": cfg.seed}, lambda: _augment(out, recorded, cfg)
    )["augmented"]
    trained = stages.run(
        "control/train",
        {
            "augmented": augmented,
            "epochs": cfg.epochs or preset.epochs,
            "seed": cfg.seed,
            "expert": "v1",
            "policy_args": list(preset.policy_args.get("lclaa", ())),
        },
        lambda: _train(out, "lclaa", augmented, backbone, preset, cfg, name="lclaa_v1", expert="v1"),
    )
    evaluated = stages.run(
        "control/eval",
        {**common, "checkpoint": trained["checkpoint"], "world": world},
        lambda: _evaluate(
            out,
            "control_v1",
            ["expert:v1", trained["checkpoint"]],
            preset,
            cfg,
            episodes_per_goal=common["episodes_per_goal"],
            world=world,
        ),
    )
    return {"recorded": recorded, "validation": trained["validation"], "results": evaluated["results"]}


def ship(summary: dict[str, Any], destination: Path | None = None) -> list[Path]:
    """Copy each trained policy's last ``pretrained_model`` to ``models/policies/checkpoints/<type>-results`` (no
    training state), naming its backbone and expert by their shipped names (the hashes keep them honest), with
    ``eval_results.json`` (its rows of the run's evaluation) and a card whose ``model-index`` is that table."""
    from hub_cards import write_cards  # lazy: upward (UPWARD_EXCEPTIONS)

    destination = destination or SHIPPED_POLICIES
    shipped = []
    for policy_type, trained in summary["trained"].items():
        target = destination / f"{policy_type}-results"
        tmp = target.with_name(f".tmp-{target.name}")
        if tmp.exists():
            shutil.rmtree(tmp)
        shutil.copytree(Path(trained["checkpoint"]).resolve(), tmp)
        config = json.loads((tmp / "config.json").read_text())
        config.update(backbone=summary.get("backbone_name", "lcla-tiny"), expert_path=summary.get("expert", "v5"))
        (tmp / "config.json").write_text(json.dumps(config, indent=4) + "\n")
        results = json.loads(Path(summary["evaluated"][policy_type]["results"]).read_text())
        source = str(target.resolve())
        for rows in results["protocols"].values():
            for row in rows.values():
                row["source"] = source
        rows = {
            "protocols": results["protocols"],
            "episodes_per_goal": results["episodes_per_goal"],
            "seed": results["seed"],
            "complete": True,
            "source": f"make results ({summary['frames']} frames, {summary['epochs']} epochs; docs/results.md)",
        }
        (tmp / EVAL_RESULTS).write_text(json.dumps(rows, indent=2) + "\n")
        if target.exists():
            shutil.rmtree(target)
        tmp.rename(target)
        write_cards(policies=[target], eval_json=target / EVAL_RESULTS)
        card = target / "README.md"
        widths = " ".join(summary["policy_args"].get(policy_type, ())) or "the paper's widths"
        card.write_text(
            card.read_text()
            + (
                "\n## Training scale (make results)\n\n"
                f"Trained by `make results` on {summary['frames']} frames of Room A "
                f"({summary['episodes_recorded']} expert episodes, random starts, 4 augmented views per frame), "
                f"{summary['epochs']} epochs, over lcla-tiny, at {widths} (the paper's H = 512 is sized for SigLIP2's "
                "768-d, 196-patch tokens; lcla-tiny has 128-d tokens and 49 patches). The evaluation above is its "
                "rows of docs/results.md.\n"
            )
        )
        shipped.append(target)
    return shipped


ABLATION_LATENT_DIMS = (128, 512)  # besides the main run's d_z = 256 (the paper's Table 4: 47.0 / 80.5 / 46.1 %)


def run_ablations(cfg: Any, argv: list[str] | None = None) -> dict[str, Any]:
    """``make results-ablations``: the paper's two other tables on the results run's data (run ``make results``
    first; its finished stages are reused, never redone): the robustness of its LCLAA in Room B (default, light
    levels, camera -0.2 / +0.2 m) and LCLAA at d_z 128 / 256 / 512 in Room B, both protocols."""
    preset = PRESETS["results"]
    out = Path(cfg.output_dir)
    stages = Stages(out / "stages")
    recorded, augmented = stages.done("record"), stages.done("augment")
    lclaa = stages.done("train/lclaa")
    if not (recorded and augmented and lclaa):
        raise ValueError(
            f"{out / 'stages'}: the results run's record, augment and train/lclaa stages are not all "
            "finished; run make results (lcla-demo --preset=results) with this output_dir first"
        )
    augmented_root = augmented["result"]["augmented"]
    backbone, _ = resolve_backbone(cfg, out)
    episodes = cfg.episodes_per_goal or preset.episodes_per_goal
    common = {
        "episodes_per_goal": episodes,
        "protocols": list(cfg.protocols or preset.protocols),
        "seed": cfg.eval_seed,
    }
    checkpoints = {256: lclaa["result"]["checkpoint"]}
    for dz in ABLATION_LATENT_DIMS:
        args = (*preset.policy_args.get("lclaa", ()), f"--latent_dim={dz}")
        dz_preset = Preset(**{**preset.__dict__, "policy_args": {**preset.policy_args, "lclaa": args}})
        config = {
            "augmented": augmented_root,
            "epochs": cfg.epochs or preset.epochs,
            "seed": cfg.seed,
            "policy_args": list(args),
        }
        checkpoints[dz] = stages.run(
            f"train/lclaa_dz{dz}",
            config,
            lambda p=dz_preset, n=f"lclaa_dz{dz}": _train(out, "lclaa", augmented_root, backbone, p, cfg, name=n),
        )["checkpoint"]
    latent = stages.run(
        "eval/latent-dim",
        {**common, "checkpoints": checkpoints},
        lambda: _evaluate(
            out,
            "latent-dim",
            [checkpoints[d] for d in sorted(checkpoints)],
            preset,
            cfg,
            suite="latent-dim",
        ),
    )
    robustness = stages.run(
        "eval/robustness",
        {**common, "checkpoint": checkpoints[256]},
        lambda: _evaluate(out, "robustness", checkpoints[256], preset, cfg, suite="robustness"),
    )
    tables = "\n".join(Path(r["table"]).read_text() for r in (latent, robustness))
    validation = {256: lclaa["result"]["validation"]} | {
        dz: stages.done(f"train/lclaa_dz{dz}")["result"]["validation"] for dz in ABLATION_LATENT_DIMS
    }
    rows = "\n".join(
        f"| {dz} | {v['latent_cosine']:.3f} | {v['latent_mse']:.4f} | {v['action_mse']:.4f} |"
        for dz, v in sorted(validation.items())
    )
    minutes = "\n".join(f"| {name} | {seconds / 60:.1f} |" for name, seconds in stages.seconds.items())
    command = " ".join(["lcla-demo", *(argv if argv is not None else sys.argv[1:])])
    report = out / "results_ablations.md"
    report.write_text(
        "# Results: the paper's robustness and latent-dimension tables (make results-ablations)\n\n"
        "Generated by `make results-ablations` (`lcla-demo --preset=results-ablations`, `models/results.py`) from "
        "the run's own files; do not edit by hand.\n\n"
        f"- Run: {out}, on make results' recording and LCLAA (d_z = 256); d_z 128 and 512 trained as it was "
        f"({cfg.epochs or preset.epochs} epochs, {' '.join(preset.policy_args.get('lclaa', ()))}).\n"
        f"- Evaluation: Room B, every goal, {episodes} episodes per goal, protocols "
        f"{', '.join(common['protocols'])}, env seeds {cfg.eval_seed} + i.\n"
        f"- Machine: {machine()}.\n- Report written at commit {commit()} (each stage's config is in its marker under "
        f"stages/); command: `{command}`.\n\n"
        f"{tables}\n**Validation of each d_z (held-out episodes, the camera view)**\n\n"
        "| d_z | latent cosine | latent MSE | action MSE through the head |\n|---|---|---|---|\n"
        f"{rows}\n\n**Wall time per stage** (minutes; stages finished by an earlier invocation keep its "
        f"minutes)\n\n| stage | minutes |\n|---|---|\n{minutes}\n"
    )
    if cfg.docs:
        shutil.copyfile(report, Path("docs") / "results_ablations.md")
    logger.info("ablations -> %s", report)
    return {"latent_dim": latent, "robustness": robustness, "report": str(report)}


def run_results(cfg: Any, argv: list[str] | None = None) -> dict[str, Any]:
    """The results preset under ``cfg.output_dir`` (``models.demo.PipelineConfig``); returns the summary."""

    preset = PRESETS["results"]
    if cfg.image_size:
        preset = Preset(**{**preset.__dict__, "image_size": tuple(cfg.image_size)})
    if cfg.num_frames:
        preset = Preset(**{**preset.__dict__, "frames": cfg.num_frames})
    out = Path(cfg.output_dir)
    stages = Stages(out / "stages")
    t_all = time.perf_counter()
    logger.info(
        "results preset: %d frames, %d epochs, %s episodes per goal, protocols %s, %s images -> %s",
        preset.frames,
        cfg.epochs or preset.epochs,
        cfg.episodes_per_goal or preset.episodes_per_goal,
        list(cfg.protocols or preset.protocols),
        preset.image_size,
        out,
    )
    recorded = stages.run(
        "record",
        {"frames": preset.frames, "seed": cfg.seed, "image_size": preset.image_size},
        lambda: _record(out, preset, cfg),
    )
    augmented = stages.run("augment", {"dataset": recorded, "seed": cfg.seed}, lambda: _augment(out, recorded, cfg))[
        "augmented"
    ]
    backbone, backbone_note = resolve_backbone(cfg, out)
    logger.info("backbone: %s", backbone_note)
    trained: dict[str, dict[str, Any]] = {}
    for policy_type in cfg.policies:
        config = {
            "augmented": augmented,
            "backbone": cfg.backbone or DEFAULT_BACKBONE,
            "epochs": cfg.epochs or preset.epochs,
            "steps": cfg.steps,
            "batch_size": cfg.batch_size,
            "seed": cfg.seed,
            "policy_args": list(preset.policy_args.get(policy_type, ())),
        }
        trained[policy_type] = stages.run(
            f"train/{policy_type}", config, lambda p=policy_type: _train(out, p, augmented, backbone, preset, cfg)
        )
    eval_config = {
        "episodes_per_goal": cfg.episodes_per_goal or preset.episodes_per_goal,
        "max_goals": cfg.max_goals or preset.max_goals,
        "protocols": list(cfg.protocols or preset.protocols),
        "seed": cfg.eval_seed,
        "image_size": preset.image_size,
    }
    evaluated = {
        "expert": stages.run("eval/expert", eval_config, lambda: _evaluate(out, "expert", "expert", preset, cfg))
    }
    for policy_type, result in trained.items():
        evaluated[policy_type] = stages.run(
            f"eval/{policy_type}",
            {**eval_config, "checkpoint": result["checkpoint"]},
            lambda p=policy_type, c=result["checkpoint"]: _evaluate(out, p, c, preset, cfg),
        )
    analysis = _analyse(out, stages, cfg, preset, recorded, augmented, backbone, trained) if cfg.analysis else {}
    summary = {
        "preset": "results",
        "frames": recorded["frames"],
        "episodes_recorded": recorded["episodes"],
        "epochs": cfg.epochs or preset.epochs,
        "policy_args": {k: list(v) for k, v in preset.policy_args.items()},
        "backbone": backbone,
        "backbone_note": backbone_note,
        "device": cfg.device,
        "dataset": recorded["dataset"],
        "augmented": augmented,
        "trained": trained,
        "evaluated": evaluated,
        "eval": eval_config,
        "stage_seconds": {k: round(v, 1) for k, v in stages.seconds.items()},
        "analysis": analysis,
        "analysis_episodes_per_goal": cfg.analysis_episodes_per_goal,
        "skipped_stages": stages.skipped,
        "wall_seconds_this_run": round(time.perf_counter() - t_all, 1),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    if cfg.ship:
        summary["shipped"] = [str(p) for p in ship(summary)]
    report = write_report(out, summary, docs=cfg.docs, argv=argv)
    logger.info("results -> %s", report)
    return summary
