"""``lcla-pretrain-backbone``: pretrain ``lcla-tiny``, a small SigLIP, on captioned frames of procedural rooms.

Steps: build (or resume) the corpus (``corpus.py``: Room A and Room B never in it), train a BPE tokenizer
with ``tokenizers`` on its captions, on ``recorders.prompts``' templates for every corpus room and on the
catalogue's category and colour words (saved as a ``PreTrainedTokenizerFast``), then train a
``SiglipModel`` from its config with SigLIP's sigmoid image-text loss (Zhai et al. 2023):
``L = -1/B sum_ij log sigmoid(z_ij (t x_i . y_j + b))`` with ``z_ij = +1`` when caption j describes image
i (one of image i's captions, or its main object's label in any phrasing: ``CaptionBank``) and ``-1``
otherwise, ``t = exp(t')`` and ``b`` learnt from SigLIP's initial values (t' = log 10, b = -10).
The training signal matches what the policies ask of the backbone (and what the probe measures): a batch
holds ``rooms_per_batch`` rooms (``draw_frames``), so a frame's negatives are mostly the other objects of its
own room rather than other rooms, and ``label_fraction`` of the captions name the main object ("red
armchair", "Go to the red armchair", ...). Frames are mirrored when their caption says nothing of left or
right. The last ``val_rooms`` rooms of the corpus are held out for the validation loss and a validation
top-1 (the probe's task on those rooms: rank "Go to the {label}" over the room's labels for frames whose
main object is central).

Outputs: ``output_dir`` a ``save_pretrained`` directory (``model.safetensors``, ``config.json``,
image processor, tokenizer, ``training_summary.json``) that ``load_backbone`` reads; ``run_dir``
``train_log.csv``, TensorBoard events (``tensorboard/``), ``loss_curve.png`` and the resumable checkpoint
(``checkpoint/``: model and AdamW state as safetensors, step and RNG state as JSON; never pickle).
Running the same command again resumes from the checkpoint and appends to the logs, cut back to the checkpoint's
step first (``models.run_log``, as ``lcla-train``'s).
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from models.run_log import Curve, RunLog

from .architecture import TinyModelConfig, build_tokenizer, image_processor, new_model, tokenizer_texts
from .checkpoint import load_checkpoint, save_checkpoint
from .corpus import CorpusConfig, build_corpus, load_corpus
from .objective import CaptionBank, draw_frames, sigmoid_loss, to_pixels
from .schedule import extend_schedule, learning_rate
from .validation import label_ranking_set, label_top1, validation_loss

logger = logging.getLogger(__name__)

CHECKPOINT = "checkpoint"
LOG_CSV = "train_log.csv"  # a row every log_every steps; val_loss and val_top1 filled on a checkpoint step's row
LOSS_CURVES = (Curve(LOG_CSV, "loss", "train"), Curve(LOG_CSV, "val_loss", "validation (held-out rooms)"))


@dataclass
class PretrainConfig:
    """``lcla-pretrain-backbone`` settings. Most often changed: ``steps``, ``corpus.rooms``, ``output_dir``."""

    corpus: CorpusConfig = field(default_factory=CorpusConfig)  # the captioned frames: --corpus.rooms, ...
    model: TinyModelConfig = field(default_factory=TinyModelConfig)  # the architecture: --model.hidden_size, ...
    output_dir: Path = Path("outputs/lcla_tiny/model")  # the save_pretrained directory written at the end
    run_dir: Path = Path("outputs/lcla_tiny/run")  # logs, loss curve and the resumable checkpoint
    steps: int = 2400  # optimiser steps in all (a resumed run continues to this; a larger one re-stretches the cosine)
    batch_size: int = 64  # image-caption pairs per step
    rooms_per_batch: int = 4  # a batch is this many rooms x batch_size / rooms_per_batch frames (0: any frames)
    label_fraction: float = 0.7  # share of a labelled frame's captions drawn as its label or a prompt naming it
    flip: bool = True  # mirror half the frames whose caption has no left / right in it
    lr: float = 1e-3  # AdamW peak learning rate
    logit_lr_scale: float = 30.0  # the temperature and bias (two scalars) learn at lr x this
    weight_decay: float = 0.05  # AdamW weight decay
    warmup_steps: int = 100  # linear warm-up, then cosine decay to 0.05 * lr
    val_rooms: int = 6  # last corpus rooms held out for the validation loss and label top-1
    log_every: int = 20  # steps between log rows
    save_every: int = 200  # steps between checkpoints
    threads: int = 1  # torch CPU threads (1: on a loaded machine more threads only contend)
    seed: int = 0  # initial weights and batch order


def pretrain(cfg: PretrainConfig) -> Path:
    """Build the corpus, train tokenizer and model (resuming ``run_dir``), write ``output_dir``; return it."""
    import torch
    from tqdm import tqdm
    from transformers import AutoTokenizer

    from lcla_data.cli import check_choices

    check_choices(cfg)
    if cfg.corpus.image_size != cfg.model.image_size:
        raise ValueError(
            f"corpus.image_size: {cfg.corpus.image_size} differs from model.image_size "
            f"{cfg.model.image_size}; expected the same side"
        )
    if not 0 <= cfg.val_rooms < cfg.corpus.rooms:
        raise ValueError(f"val_rooms: expected 0 .. {cfg.corpus.rooms - 1} (corpus.rooms - 1), found {cfg.val_rooms}")
    torch.set_num_threads(cfg.threads)
    run_dir = Path(cfg.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    build_corpus(cfg.corpus)
    seeds = [cfg.corpus.first_seed + i for i in range(cfg.corpus.rooms)]
    images, records = load_corpus(cfg.corpus.root, seeds)
    held = {f"procedural:{s}" for s in seeds[len(seeds) - cfg.val_rooms :]}
    train_idx = np.array([i for i, r in enumerate(records) if r["room"] not in held])
    val_idx = np.array([i for i, r in enumerate(records) if r["room"] in held])
    logger.info(
        "corpus: %d frames (%d train, %d held out in %d rooms)",
        len(records),
        len(train_idx),
        len(val_idx),
        cfg.val_rooms,
    )

    tokenizer_dir = run_dir / "tokenizer"
    if not (tokenizer_dir / "tokenizer.json").is_file():
        build_tokenizer(tokenizer_texts(records, seeds), cfg.model).save_pretrained(tokenizer_dir)
    tokenizer = AutoTokenizer.from_pretrained(tokenizer_dir, local_files_only=True)
    bank = CaptionBank(records, tokenizer, cfg.model.max_length, cfg.label_fraction)
    train_rooms = sorted({records[i]["room"] for i in train_idx})
    by_room = [np.array([i for i in train_idx if records[i]["room"] == room]) for room in train_rooms]
    ranking = label_ranking_set(records, val_idx, tokenizer, cfg.model.max_length)
    pixels_all = torch.from_numpy(images)

    model = new_model(cfg.model, tokenizer, cfg.seed)
    logit = {"logit_scale", "logit_bias"}
    decay = [p for n, p in model.named_parameters() if p.ndim > 1]
    no_decay = [p for n, p in model.named_parameters() if p.ndim <= 1 and n not in logit]
    optimizer = torch.optim.AdamW(
        [
            {"params": decay, "weight_decay": cfg.weight_decay, "lr_scale": 1.0},
            {"params": no_decay, "weight_decay": 0.0, "lr_scale": 1.0},
            {"params": [model.logit_scale, model.logit_bias], "weight_decay": 0.0, "lr_scale": cfg.logit_lr_scale},
        ],
        lr=cfg.lr,
    )
    state = {"step": 0, "samples": 0, "elapsed_s": 0.0, "rng": cfg.seed}
    checkpoint = run_dir / CHECKPOINT
    if (checkpoint / "state.json").is_file():
        state = load_checkpoint(checkpoint, model, optimizer)
        logger.info("resumed %s at step %d", checkpoint, state["step"])
    state["schedule"] = extend_schedule(state, cfg.steps)
    n_params = sum(p.numel() for p in model.parameters())
    logger.info(
        "lcla-tiny: %.2f M parameters, %d^2 input, %d patches",
        n_params / 1e6,
        cfg.model.image_size,
        (cfg.model.image_size // cfg.model.patch_size) ** 2,
    )

    rng = np.random.default_rng([cfg.seed, state["step"]])
    val_rng = np.random.default_rng(cfg.seed)
    val_frames = (
        val_rng.choice(val_idx, size=min(len(val_idx), 4 * cfg.batch_size), replace=False)
        if len(val_idx)
        else np.array([], int)
    )
    val_caps = bank.draw(val_frames, val_rng) if len(val_frames) else None

    def val_loss() -> float:
        if val_caps is None:
            return float("nan")
        model.eval()
        loss = validation_loss(model, pixels_all, val_frames, val_caps, bank, cfg.batch_size)
        model.train()
        return loss

    def val_top1() -> float | None:
        if ranking is None:
            return None
        model.eval()
        score = label_top1(model, pixels_all, *ranking)
        model.train()
        return score

    log = RunLog(run_dir, (LOG_CSV,), resume_step=state["step"])  # rows after the checkpoint's step are cut
    model.train()
    bar = tqdm(total=cfg.steps, initial=state["step"], desc="pretrain lcla-tiny", unit="step")
    window: list[float] = []
    tick, tick_samples = time.perf_counter(), 0
    try:
        while state["step"] < cfg.steps:
            step = state["step"]
            for group in optimizer.param_groups:
                group["lr"] = learning_rate(step, cfg.lr, cfg.warmup_steps, cfg.steps) * group["lr_scale"]
            frames = draw_frames(rng, by_room, cfg.batch_size, cfg.rooms_per_batch)
            ids, input_ids, attention_mask = bank.draw(frames, rng)
            batch = pixels_all[frames]
            if cfg.flip:  # a mirrored frame keeps every caption that says nothing of left and right
                mirror = torch.from_numpy(rng.random(len(frames)) < 0.5) & ~bank.sided[ids]
                batch = torch.where(mirror[:, None, None, None], batch.flip(2), batch)
            loss = sigmoid_loss(model, to_pixels(batch), input_ids, attention_mask, bank.positives(frames, ids))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            optimizer.step()
            state["step"] += 1
            state["samples"] += cfg.batch_size
            tick_samples += cfg.batch_size
            window.append(loss.item())
            bar.update(1)
            bar.set_postfix(loss=f"{window[-1]:.3f}")
            last = state["step"] == cfg.steps
            if state["step"] % cfg.log_every == 0 or last:
                now = time.perf_counter()
                state["elapsed_s"] += now - tick
                validation = val_loss() if state["step"] % cfg.save_every == 0 or last else None
                ranked = val_top1() if validation is not None else None
                row = {
                    "step": state["step"],
                    "epoch": round(state["samples"] / len(train_idx), 3),
                    "samples": state["samples"],
                    "loss": round(float(np.mean(window)), 5),
                    "val_loss": "" if validation is None else round(validation, 5),
                    "val_top1": "" if ranked is None else round(ranked, 4),
                    "lr": f"{learning_rate(step, cfg.lr, cfg.warmup_steps, cfg.steps):.3g}",
                    "samples_per_s": round(tick_samples / (now - tick), 1),
                    "elapsed_s": round(state["elapsed_s"]),
                }
                log.append(LOG_CSV, row)
                log.scalars(
                    state["step"],
                    {
                        "loss/train": row["loss"],
                        **({} if validation is None else {"loss/validation": validation}),
                        **({} if ranked is None else {"top1/validation": ranked}),
                        "samples_per_s": row["samples_per_s"],
                    },
                )
                window, tick, tick_samples = [], time.perf_counter(), 0
            if state["step"] % cfg.save_every == 0 or last:
                save_checkpoint(checkpoint, model, optimizer, state)
                log.plot(LOSS_CURVES, ylabel="sigmoid loss", log_scale=True)
    finally:
        bar.close()
        log.close()

    out = Path(cfg.output_dir)
    model.save_pretrained(out)
    image_processor(cfg.model).save_pretrained(out)
    tokenizer.save_pretrained(out)
    rows = log.rows(LOG_CSV)
    vals = [float(r["val_loss"]) for r in rows if r["val_loss"]]
    summary = {
        "parameters": n_params,
        "steps": state["step"],
        "samples": state["samples"],
        "train_frames": len(train_idx),
        "val_frames": len(val_idx),
        "final_train_loss": float(rows[-1]["loss"]),
        "first_train_loss": float(rows[0]["loss"]),
        "final_val_loss": vals[-1] if vals else None,
        "final_val_top1": float(rows[-1]["val_top1"]) if rows[-1].get("val_top1") else None,
        "train_seconds": round(state["elapsed_s"]),
        "schedule": state["schedule"],
        "config": json.loads(json.dumps(asdict(cfg), default=str)),
    }
    (out / "training_summary.json").write_text(json.dumps(summary, indent=1))
    logger.info(
        "wrote %s (%d steps, train loss %.4f, validation loss %s)",
        out,
        state["step"],
        summary["final_train_loss"],
        summary["final_val_loss"],
    )
    return out


def main(argv: list[str] | None = None) -> None:
    from lcla_data.cli import run_cli

    run_cli("pretrain-backbone", PretrainConfig, pretrain, argv)


if __name__ == "__main__":
    main()
