"""``lcla-train``: train an LCLAA, PELA or LCBC policy on a recorded (augmented) lcla dataset.

    lcla-train --policy.type=lclaa --dataset.root=outputs/datasets/room_a_expert_aug --output_dir=outputs/train/lclaa

Built on lerobot's parts: ``make_policy`` from the dataset's metadata, the policy's processor pipeline,
``LeRobotDataset`` (episodes split into train and held-out validation), lerobot's optimizer/scheduler
presets (AdamW, cosine with warm-up) and training-state files, and ``accelerate`` (mixed precision on a
GPU, several GPUs under ``accelerate launch``). The frozen backbone's features come from the embedding
cache (``models.embeddings.cache.EmbeddingCache``, one per camera view) when ``--cache=true`` and it fits on
disk; otherwise they are computed on the fly from the decoded frames.

Every ``--policy.<field>`` flag goes to the chosen policy's config (``LCLAAConfig``, ``PELAConfig``,
``LCBCConfig``: ``--policy.latent_dim``, ``--policy.backbone``, ``--policy.hidden_dim``, ...).

Writes under ``--output_dir``: ``checkpoints/<step>/pretrained_model`` (policy, processors, this config)
and ``training_state`` after every epoch and every ``--save_every`` steps (``checkpoints/last`` points at the
newest; each is written to a temp directory and renamed, so a checkpoint is complete or absent: ``models.run_log``),
``train_log.csv``, ``val_log.csv``, TensorBoard events in ``tensorboard/`` and ``loss_curve.png``.
``--resume=true`` continues from ``checkpoints/last``, mid-epoch too: epoch e visits the frames in the order of
a permutation seeded by (seed, e), so the resumed run skips the batches already taken and ends with the same
weights as an uninterrupted one (the logs are cut back to the checkpoint's step first).

The settings are ``models.train_config``; the data, batches and validation ``models.train_data``.
"""

from __future__ import annotations

import logging
import math
import sys
from pathlib import Path
from typing import Any

from lcla_data import schema
from lcla_data.cli import run_cli
from lcla_data.dataset import check_dataset_expert, open_dataset
from lcla_data.files import check_safetensors, read_json
from lcla_data.hub import check_can_push, push_folder
from lcla_data.info import read_info
from models.run_log import Curve, RunLog, write_checkpoint
from models.train_config import TrainConfig, TrainError
from models.train_data import (
    CachedFrames,
    Features,
    build_caches,
    check_views,
    epoch_order,
    make_loader,
    prepare_batch,
    split_episodes,
    validate,
)

logger = logging.getLogger("models.train")  # not __name__: `python -m models.train` runs it as __main__

TRAIN_LOG, VAL_LOG = "train_log.csv", "val_log.csv"  # in output_dir; cut back to the checkpoint's step on resume
LOSS_CURVES = (Curve(TRAIN_LOG, "loss", "train loss"), Curve(VAL_LOG, "loss", "validation loss", "o-"))


# ---------------------------------------------------------------------------------------------- argv
def split_policy_args(argv: list[str]) -> tuple[list[str], list[str]]:
    """(train args with ``--policy.type`` kept, the other ``--policy.<field>`` args as ``--<field>``).

    Both forms argparse accepts: ``--policy.hidden_dim=256`` and ``--policy.hidden_dim 256`` (every draccus
    flag takes one value, so the argument after a ``--policy.<field>`` without ``=`` is its value)."""
    train_args, policy_args = [], []
    i = 0
    while i < len(argv):
        arg = argv[i]
        i += 1
        if not arg.startswith("--policy.") or arg.split("=", 1)[0] == "--policy.type":
            train_args.append(arg)
            continue
        policy_args.append("--" + arg[len("--policy.") :])
        # "--policy.x 256": 256 is x's value; before another flag there is none, and draccus says so
        if "=" not in arg and i < len(argv) and not argv[i].startswith("--"):
            policy_args.append(argv[i])
            i += 1
    return train_args, policy_args


def make_policy_config(policy_type: str, policy_args: list[str], device: str) -> Any:
    import draccus
    from lerobot.configs import PreTrainedConfig

    import models.policies  # noqa: F401  # lazy: lerobot (registers the policy types)

    config_class = PreTrainedConfig.get_choice_class(policy_type)
    try:
        config = draccus.parse(
            config_class=config_class,
            args=[*policy_args, f"--device={device}"],
            prog=f"lcla-train --policy.type={policy_type}",
        )
    except SystemExit as exc:  # draccus printed which flag is wrong
        raise TrainError(f"--policy.*: not valid for policy type {policy_type!r}: {policy_args}") from exc
    except draccus.utils.ParsingError as exc:  # a config check failed: its ValueError names the field
        cause = exc.__cause__
        raise TrainError(str(cause) if isinstance(cause, ValueError) else f"--policy.*: {exc}") from exc
    return config


# ---------------------------------------------------------------------------------------------- checkpoints
def newest_checkpoint(output_dir: Path) -> Path | None:
    """The checkpoint a resume continues from: the highest-numbered one under ``output_dir/checkpoints`` (each is
    complete, written aside and then renamed). ``last`` links to it, except after a kill between the rename and
    the link's update."""
    steps = [p for p in (Path(output_dir) / "checkpoints").glob("[0-9]*") if p.is_dir() and p.name.isdigit()]
    return max(steps, key=lambda p: int(p.name)) if steps else None


def save_checkpoint(
    cfg: TrainConfig,
    step: int,
    policy: Any,
    preprocessor: Any,
    postprocessor: Any,
    optimizer: Any,
    scheduler: Any,
    val_metrics: dict[str, float],
) -> Path:
    import json

    import draccus
    from lerobot.common.train_utils import save_training_state, update_last_checkpoint

    directory = cfg.output_dir / "checkpoints" / f"{step:06d}"
    with write_checkpoint(directory) as tmp:  # complete or absent: written aside, then renamed
        pretrained = tmp / "pretrained_model"
        policy.save_pretrained(pretrained)
        preprocessor.save_pretrained(pretrained)
        postprocessor.save_pretrained(pretrained)
        (pretrained / "lcla_train_config.json").write_text(
            json.dumps({"train": draccus.encode(cfg), "validation": val_metrics}, indent=2, default=str) + "\n"
        )
        save_training_state(tmp, step, optimizer, scheduler)
    update_last_checkpoint(directory)
    return directory


def train(cfg: TrainConfig, policy_args: list[str] | None = None) -> dict[str, float]:
    """Train; returns the last validation metrics."""
    # Every check that needs no heavy library runs before torch, accelerate and lerobot are imported.
    if cfg.push_to_hub:
        check_can_push(cfg.hub_repo_id)  # before any work: offline fails in one line, not after training
    read_info(cfg.dataset.root)  # a usable dataset root, or one line naming what is wrong
    if cfg.epochs < 1 or cfg.batch_size < 1 or (cfg.steps is not None and cfg.steps < 1):
        raise TrainError(
            f"epochs, batch_size and steps must be >= 1; found {cfg.epochs}, {cfg.batch_size}, {cfg.steps}"
        )
    if cfg.save_every is not None and cfg.save_every < 1:
        raise TrainError(f"save_every: expected >= 1 steps (or None), found {cfg.save_every}")
    last = newest_checkpoint(cfg.output_dir)
    if cfg.resume and last is None:
        raise TrainError(f"output_dir: nothing to resume, {cfg.output_dir / 'checkpoints'} holds no checkpoint")
    if cfg.resume and (cfg.output_dir / "checkpoints" / "last").resolve() != last.resolve():
        from lerobot.common.train_utils import update_last_checkpoint

        logger.warning(
            "%s: checkpoints/last did not point at the newest checkpoint (a kill between the rename and "
            "the link's update); it does now",
            last,
        )
        update_last_checkpoint(last)
    if not cfg.resume and cfg.output_dir.exists() and any(cfg.output_dir.iterdir()):
        raise TrainError(
            f"output_dir: {cfg.output_dir} exists and is not empty; pass --resume=true to continue "
            "it or choose another --output_dir"
        )

    import torch
    from accelerate import Accelerator
    from accelerate.utils import set_seed
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from tqdm import tqdm

    mixed = cfg.mixed_precision
    if mixed == "auto":
        mixed = "bf16" if torch.cuda.is_available() else "no"
    accelerator = Accelerator(mixed_precision=mixed)
    set_seed(cfg.seed)
    is_main = accelerator.is_main_process

    if cfg.resume:  # the checkpoint's own config (and type); --policy.<field> flags override it
        from lerobot.configs import PreTrainedConfig

        import models.policies  # noqa: F401  # lazy: lerobot (registers the policy types)

        policy_cfg = PreTrainedConfig.from_pretrained(
            last / "pretrained_model", cli_overrides=[*(policy_args or []), f"--device={accelerator.device.type}"]
        )
        policy_cfg.pretrained_path = last / "pretrained_model"
    elif cfg.init_from is not None:  # a warm start (on-policy rounds, models.online): weights only
        from lerobot.configs import PreTrainedConfig

        import models.policies  # noqa: F401  # lazy: lerobot (registers the policy types)

        start = Path(cfg.init_from)
        start = start if (start / "config.json").is_file() else start / "checkpoints" / "last" / "pretrained_model"
        if not (start / "config.json").is_file():
            raise TrainError(
                f"init_from: {cfg.init_from} holds no policy checkpoint (config.json); expected an "
                "lcla-train output directory or its pretrained_model"
            )
        read_json(start / "config.json", "policy's config.json (lcla-train writes it beside the weights)")
        check_safetensors(start / "model.safetensors")  # whole, before lerobot's loader sees it
        policy_cfg = PreTrainedConfig.from_pretrained(
            start, cli_overrides=[*(policy_args or []), f"--device={accelerator.device.type}"]
        )
        policy_cfg.pretrained_path = start
    else:
        policy_cfg = make_policy_config(cfg.policy.type, policy_args or [], accelerator.device.type)
    info = read_info(cfg.dataset.root)
    check_views(cfg, policy_cfg.train_views, info)
    needs = [policy_cfg.camera, schema.ACTION, schema.STATE]
    if policy_cfg.type != "lcbc":
        needs.append(policy_cfg.latent_key)
    train_eps, val_eps = split_episodes(int(info["total_episodes"]), cfg.dataset.val_fraction, cfg.dataset.split_seed)
    if not 0.0 < cfg.dataset.train_fraction <= 1.0:
        raise TrainError(f"dataset.train_fraction: expected a value in (0, 1], found {cfg.dataset.train_fraction}")
    train_eps = train_eps[: max(1, round(cfg.dataset.train_fraction * len(train_eps)))]  # validation stays the same
    train_ds = open_dataset(cfg.dataset.root, require=needs, episodes=train_eps)
    val_ds = open_dataset(cfg.dataset.root, require=needs, episodes=val_eps)

    policy = make_policy(policy_cfg, ds_meta=train_ds.meta)
    if getattr(policy, "uses_expert", False):  # the recorded latents must be this expert's (issue 8)
        check_dataset_expert(
            cfg.dataset.root, policy.expert.weights_hash(), f"the policy's expert {policy.expert.source!r}"
        )
    policy.train()
    preprocessor, postprocessor = make_pre_post_processors(policy_cfg, dataset_stats=train_ds.meta.stats)
    views = [k for k in policy_cfg.train_views if k in train_ds.meta.camera_keys] or [policy_cfg.camera]
    keep = [k for k in (policy_cfg.latent_key, schema.ACTION, schema.STATE) if k in info["features"]]
    with accelerator.main_process_first():  # the main process builds the caches, the others open them
        caches = build_caches(cfg, policy, views)
    features = Features(caches)
    if caches and set(caches) == set(views):  # every view cached: no video decoding
        train_data, val_data = CachedFrames(train_ds, keep), CachedFrames(val_ds, keep)
        logger.info("features from the embedding cache: %s", ", ".join(str(c.directory) for c in caches.values()))
    else:
        train_data, val_data = train_ds, val_ds
        logger.info("features computed on the fly by %s", policy_cfg.backbone)
    val_loader = make_loader(val_data, cfg)
    steps_per_epoch = math.ceil(math.ceil(len(train_data) / cfg.batch_size) / accelerator.num_processes)
    total_steps = cfg.epochs * steps_per_epoch if cfg.steps is None else min(cfg.steps, cfg.epochs * steps_per_epoch)
    optimizer = policy_cfg.get_optimizer_preset().build(policy.get_optim_params())
    scheduler_cfg = policy_cfg.get_scheduler_preset()
    scheduler_cfg.num_warmup_steps = min(scheduler_cfg.num_warmup_steps, max(1, total_steps // 10))
    scheduler = scheduler_cfg.build(optimizer, total_steps)
    grad_clip = policy_cfg.get_optimizer_preset().grad_clip_norm

    step = 0
    if cfg.resume:
        from lerobot.common.train_utils import load_training_state

        step, optimizer, scheduler = load_training_state(last.resolve(), optimizer, scheduler)
        logger.info("resuming %s at step %d", last.resolve(), step)
    policy, optimizer, scheduler = accelerator.prepare(policy, optimizer, scheduler)
    model = accelerator.unwrap_model(policy)

    cfg.output_dir.mkdir(parents=True, exist_ok=True)
    log = RunLog(cfg.output_dir, (TRAIN_LOG, VAL_LOG), resume_step=step) if is_main else None
    if is_main:
        logger.info(
            "%s: %d adapter parameters (backbone %s and expert frozen, not trained, not saved); %d train / "
            "%d validation episodes, %d frames x %d view(s); %d steps of batch %d; mixed precision %s",
            policy_cfg.type,
            model.num_adapter_parameters(),
            policy_cfg.backbone,
            len(train_eps),
            len(val_eps),
            len(train_ds),
            len(views),
            total_steps,
            cfg.batch_size,
            mixed,
        )
    bar = tqdm(
        total=total_steps,
        initial=step,
        desc=f"lcla-train {policy_cfg.type}",
        unit="step",
        disable=not (cfg.progress and is_main),
    )
    metrics: dict[str, float] = {}
    if cfg.resume:  # the checkpoint's validation, until the next epoch's end replaces it
        metrics = read_json(
            last / "pretrained_model" / "lcla_train_config.json", "lcla-train settings of the checkpoint to resume"
        ).get("validation", {})

    def checkpoint(epoch_end: bool) -> None:
        nonlocal metrics
        if not is_main:
            return
        if epoch_end:
            metrics = validate(model, val_loader, preprocessor, features, keep)
            log.append(VAL_LOG, {"step": step, "epoch": epoch + 1, **metrics})
            log.scalars(step, {f"val/{k}": v for k, v in metrics.items()})
            log.flush()
            log.plot(LOSS_CURVES)
        directory = save_checkpoint(cfg, step, model, preprocessor, postprocessor, optimizer, scheduler, metrics)
        if epoch_end:
            logger.info(
                "epoch %d (step %d): validation %s; checkpoint %s",
                epoch + 1,
                step,
                ", ".join(f"{k} {v:.4f}" for k, v in metrics.items()),
                directory,
            )

    try:
        for epoch in range(step // max(steps_per_epoch, 1), cfg.epochs):
            if step >= total_steps:
                break
            taken = step - epoch * steps_per_epoch  # batches of this epoch already trained (resume)
            order = epoch_order(len(train_data), cfg.seed, epoch)[taken * cfg.batch_size * accelerator.num_processes :]
            for raw in accelerator.prepare(make_loader(train_data, cfg, order)):
                batch = prepare_batch(raw, preprocessor, features, keep)
                with accelerator.autocast():
                    loss, terms = policy(batch)
                accelerator.backward(loss)
                if grad_clip > 0:
                    accelerator.clip_grad_norm_(policy.parameters(), grad_clip)
                optimizer.step()
                optimizer.zero_grad()
                scheduler.step()
                step += 1
                bar.update(1)
                bar.set_postfix(loss=f"{loss.item():.4f}")
                if log is not None and (step % cfg.log_every == 0 or step == total_steps):
                    lr, value = scheduler.get_last_lr()[0], loss.item()
                    log.append(TRAIN_LOG, {"step": step, "epoch": epoch, "lr": lr, "loss": value, **terms})
                    log.scalars(
                        step, {"train/loss": value, "train/lr": lr, **{f"train/{k}": v for k, v in terms.items()}}
                    )
                if step >= total_steps:
                    break
                if cfg.save_every and step % cfg.save_every == 0 and step != (epoch + 1) * steps_per_epoch:
                    checkpoint(epoch_end=False)
            checkpoint(epoch_end=True)
            accelerator.wait_for_everyone()
    finally:
        bar.close()
        if log is not None:
            log.close()
    if cfg.push_to_hub and is_main:
        push_policy(cfg)
    return metrics


def push_policy(cfg: TrainConfig) -> None:
    """Write the card of the last checkpoint and upload its ``pretrained_model`` to ``cfg.hub_repo_id``."""
    from hub_cards.models import policy_card  # lazy: upward (UPWARD_EXCEPTIONS)

    pretrained = cfg.output_dir / "checkpoints" / "last" / "pretrained_model"
    policy_card(pretrained).save(pretrained / "README.md")
    push_folder(pretrained, cfg.hub_repo_id, "model", "lcla-train")


def main(argv: list[str] | None = None) -> None:
    train_args, policy_args = split_policy_args(list(sys.argv[1:] if argv is None else argv))
    run_cli("train", TrainConfig, lambda cfg: train(cfg, policy_args), train_args)


if __name__ == "__main__":
    main()
