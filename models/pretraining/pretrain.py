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
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from models.run_log import Curve, RunLog, write_checkpoint

from .corpus import CorpusConfig, build_corpus, corpus_texts, load_corpus

logger = logging.getLogger(__name__)

CHECKPOINT = "checkpoint"
LOG_CSV = "train_log.csv"  # a row every log_every steps; val_loss and val_top1 filled on a checkpoint step's row
LOSS_CURVES = (Curve(LOG_CSV, "loss", "train"), Curve(LOG_CSV, "val_loss", "validation (held-out rooms)"))
LABELLED = (0.02, 0.15)  # a frame is labelled when its main object covers >= 2 % and its centre is +- 0.15 of middle
CENTRAL = (0.02, 0.12)  # validation top-1 frames: as the probe's (>= 2 %, +- 0.12 of the middle)


@dataclass
class TinyModelConfig:
    """The SigLIP architecture of ``lcla-tiny`` (``transformers.SiglipConfig``): both towers one width."""

    image_size: int = 112  # px, model input side (the corpus's image_size)
    patch_size: int = 16  # px: (112 / 16)^2 = 49 patch tokens
    hidden_size: int = 128  # width of both towers and of the pooled embeddings
    intermediate_size: int = 512  # MLP width
    num_heads: int = 2  # attention heads per layer
    vision_layers: int = 4  # vision transformer layers
    text_layers: int = 3  # text transformer layers
    max_length: int = 32  # text tokens (SigLIP pads every text to this; its pooled token is the last)
    vocab_size: int = 1024  # BPE vocabulary of the trained tokenizer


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


def build_tokenizer(texts: list[str], cfg: TinyModelConfig) -> Any:
    """The BPE tokenizer (SigLIP's special tokens) trained on ``texts`` as a ``PreTrainedTokenizerFast``."""
    from models.backbones.tiny import SPECIAL_TOKENS, train_tokenizer

    return train_tokenizer(SPECIAL_TOKENS["siglip"], texts, vocab_size=cfg.vocab_size, max_length=cfg.max_length)


def tokenizer_texts(records: list[dict[str, Any]], seeds: list[int]) -> list[str]:
    """Captions, the prompt set of every corpus room, and the catalogue's category and colour words."""
    from recorders.prompts import room_prompt_set
    from recorders.sim.catalogue import load_catalogue
    from recorders.sim.procedural import procedural_room

    texts = corpus_texts(records)
    for seed in seeds:
        for goal in room_prompt_set(procedural_room(seed))["goals"].values():
            texts += [p["text"] for p in goal["prompts"]]
    catalogue = load_catalogue()
    words = [c.name.replace("_", " ") for c in catalogue.categories + catalogue.clutter]
    colors = sorted({color for c in catalogue.categories for color in c.colors})
    texts += words + colors + [f"{color} {word}" for color in colors for word in words]
    return texts


def tiny_siglip_config(cfg: TinyModelConfig, tokenizer: Any) -> Any:
    from transformers import SiglipConfig

    tower = {
        "hidden_size": cfg.hidden_size,
        "intermediate_size": cfg.intermediate_size,
        "num_attention_heads": cfg.num_heads,
    }
    pad = tokenizer.convert_tokens_to_ids(tokenizer.pad_token)
    eos = tokenizer.convert_tokens_to_ids(tokenizer.eos_token)
    text = {
        **tower,
        "num_hidden_layers": cfg.text_layers,
        "vocab_size": len(tokenizer),
        "max_position_embeddings": cfg.max_length,
        "pad_token_id": pad,
        "eos_token_id": eos,
        "bos_token_id": None,
        "projection_size": cfg.hidden_size,
    }
    vision = {
        **tower,
        "num_hidden_layers": cfg.vision_layers,
        "image_size": cfg.image_size,
        "patch_size": cfg.patch_size,
    }
    return SiglipConfig(text_config=text, vision_config=vision)


def new_model(cfg: TinyModelConfig, tokenizer: Any, seed: int) -> Any:
    """A freshly initialised ``SiglipModel`` with SigLIP's initial temperature and bias."""
    import torch
    from transformers import SiglipModel

    torch.manual_seed(seed)
    model = SiglipModel(tiny_siglip_config(cfg, tokenizer))
    with torch.no_grad():
        model.logit_scale.fill_(math.log(10.0))
        model.logit_bias.fill_(-10.0)
    return model


def image_processor(cfg: TinyModelConfig) -> Any:
    from transformers import SiglipImageProcessor

    return SiglipImageProcessor(size={"height": cfg.image_size, "width": cfg.image_size})


def sigmoid_loss(model: Any, pixel_values: Any, input_ids: Any, attention_mask: Any, same: Any) -> Any:
    """SigLIP's pairwise sigmoid loss; ``same[i, j]``: caption j is a positive for image i."""
    import torch.nn.functional as F

    out = model(input_ids=input_ids, attention_mask=attention_mask, pixel_values=pixel_values)
    logits = out.logits_per_image  # (B images, B texts): t x.y + b
    signs = same.float() * 2 - 1
    return -F.logsigmoid(signs * logits).sum() / logits.shape[0]


def to_pixels(images: Any) -> Any:
    """uint8 (B, H, W, 3) frames of the corpus as SigLIP's input: (B, 3, H, W), (x / 255 - 0.5) / 0.5."""
    return images.permute(0, 3, 1, 2).float().div(127.5).sub(1.0)


LABEL_TEMPLATES = ("{noun}", "Go to the {noun}", "Navigate to the {noun}", "Find the {noun}")


def _main_within(record: dict[str, Any], bounds: tuple[float, float]) -> bool:
    main = next((v for v in record["visible"] if v["name"] == record["main"]), None)
    return main is not None and main["fraction"] >= bounds[0] and abs(main["column"] - 0.5) <= bounds[1]


def frame_label(record: dict[str, Any]) -> str | None:
    """The label of a frame's main object ("red armchair", the second of its captions: ``corpus.captions_for``)
    when that object is central and not tiny (``LABELLED``), else None: a label is what the frame shows."""
    captions = record["captions"]
    return captions[1] if len(captions) == 4 and _main_within(record, LABELLED) else None


class CaptionBank:
    """Every caption tokenised once; per frame the ids of its captions and of the prompts naming its label.

    A caption's meaning is its text, except that the label and the prompts naming it ("Go to the red chair")
    share one meaning: caption j is a positive for frame i when its meaning is one of frame i's (SigLIP's
    sigmoid loss with several positives), so two frames of the red chair are never each other's negatives."""

    def __init__(self, records: list[dict[str, Any]], tokenizer: Any, max_length: int, label_fraction: float = 0.0):
        import torch

        labels = [frame_label(r) for r in records]
        named = {t.format(noun=label): label for label in set(labels) - {None} for t in LABEL_TEMPLATES}
        texts = sorted({c for r in records for c in r["captions"]} | set(named))
        index = {t: i for i, t in enumerate(texts)}
        meanings = sorted({named.get(t, "text:" + t) for t in texts})
        meaning_index = {m: i for i, m in enumerate(meanings)}
        tokens = tokenizer(texts, padding="max_length", truncation=True, max_length=max_length, return_tensors="pt")
        self.input_ids, self.attention_mask = tokens["input_ids"], tokens["attention_mask"]
        self.meaning = torch.tensor([meaning_index[named.get(t, "text:" + t)] for t in texts])
        self.sided = torch.tensor([("left" in t or "right" in t) for t in texts])
        self.label_fraction = label_fraction
        self.per_frame, self.per_label, self.frame_meanings = [], [], []
        for r, label in zip(records, labels, strict=True):
            captions = r["captions"]
            if label is None and len(captions) == 4:  # an off-centre or tiny object: its description and place only
                captions = [captions[0], captions[3]]
            own = [index[c] for c in captions if label is None or c != label]
            nouns = [index[t.format(noun=label)] for t in LABEL_TEMPLATES] if label is not None else []
            self.per_frame.append(own)
            self.per_label.append(nouns)
            self.frame_meanings.append({int(self.meaning[i]) for i in own + nouns})

    def draw(self, frames: np.ndarray, rng: np.random.Generator) -> Any:
        """One caption per frame: (caption ids, input_ids, attention_mask)."""
        import torch

        ids = []
        for f in frames:
            pool = self.per_label[f] if self.per_label[f] and rng.random() < self.label_fraction else self.per_frame[f]
            ids.append(pool[int(rng.integers(len(pool)))])
        ids = torch.tensor(ids)
        return ids, self.input_ids[ids], self.attention_mask[ids]

    def positives(self, frames: np.ndarray, ids: Any) -> Any:
        """(B, B) bool: caption ``ids[j]`` is a positive for frame ``frames[i]``."""
        import torch

        meaning = self.meaning[ids].tolist()
        return torch.tensor([[m in self.frame_meanings[f] for m in meaning] for f in frames])


def draw_frames(
    rng: np.random.Generator, by_room: list[np.ndarray], batch_size: int, rooms_per_batch: int
) -> np.ndarray:
    """A batch of frame indices: ``rooms_per_batch`` rooms with an equal share each (the negatives of a frame are
    then mostly other objects of its own room, as in the probe), or any frames when ``rooms_per_batch`` is 0."""
    if rooms_per_batch <= 0:
        everything = np.concatenate(by_room)
        return rng.choice(everything, size=batch_size, replace=len(everything) < batch_size)
    rooms = rng.choice(len(by_room), size=min(rooms_per_batch, len(by_room)), replace=False)
    shares = np.full(len(rooms), batch_size // len(rooms))
    shares[: batch_size - shares.sum()] += 1
    return np.concatenate(
        [rng.choice(by_room[r], size=n, replace=len(by_room[r]) < n) for r, n in zip(rooms, shares, strict=True)]
    )


def label_ranking_set(
    records: list[dict[str, Any]], frames: np.ndarray, tokenizer: Any, max_length: int
) -> tuple[np.ndarray, Any, Any, list[np.ndarray]] | None:
    """The held-out frames whose main object is visible and central (``CENTRAL``), with "Go to the {label}" for
    every target label of their room, tokenised: what ``label_top1`` ranks (the probe's task on corpus rooms)."""
    from recorders.sim.procedural import procedural_room

    chosen, truth, room_labels = [], [], {}
    for f in frames:
        r = records[f]
        if frame_label(r) is None or not _main_within(r, CENTRAL):
            continue
        if r["room"] not in room_labels:
            room_labels[r["room"]] = list(
                dict.fromkeys(o.label for o in procedural_room(int(r["room"].split(":")[1])).objects)
            )
        chosen.append(f)
        truth.append((r["room"], frame_label(r)))
    if not chosen:
        return None
    texts = [f"Go to the {label}" for labels in room_labels.values() for label in labels]
    offsets, start = {}, 0
    for room, labels in room_labels.items():
        offsets[room] = (start, labels)
        start += len(labels)
    tokens = tokenizer(texts, padding="max_length", truncation=True, max_length=max_length, return_tensors="pt")
    candidates = [np.arange(offsets[room][0], offsets[room][0] + len(offsets[room][1])) for room, _ in truth]
    answers = np.array([offsets[room][0] + offsets[room][1].index(label) for room, label in truth])
    return np.array(chosen), tokens, answers, candidates


def label_top1(
    model: Any,
    pixels_all: Any,
    frames: np.ndarray,
    tokens: Any,
    answers: np.ndarray,
    candidates: list[np.ndarray],
    batch: int = 64,
) -> float:
    """Share of ``frames`` whose own room's label ranked first (cosine of the pooled embeddings) is the true one."""
    import torch
    import torch.nn.functional as F

    with torch.no_grad():
        text = F.normalize(
            model.text_model(input_ids=tokens["input_ids"], attention_mask=tokens["attention_mask"]).pooler_output,
            dim=-1,
        )
        hits = 0
        for start in range(0, len(frames), batch):
            sl = slice(start, start + batch)
            image = F.normalize(
                model.vision_model(pixel_values=to_pixels(pixels_all[frames[sl]])).pooler_output, dim=-1
            )
            scores = image @ text.T
            for row, cands, answer in zip(scores, candidates[sl], answers[sl], strict=True):
                hits += int(cands[int(row[torch.from_numpy(cands)].argmax())] == answer)
    return hits / len(frames)


def _lr(step: int, cfg: PretrainConfig) -> float:
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    progress = (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps)
    return cfg.lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(1.0, progress))))


def extend_schedule(state: dict[str, Any], steps: int) -> list[dict[str, int]]:
    """The run's ``--steps`` history: one ``{"from_step", "steps"}`` per ``steps`` it ran under, this one appended
    when it differs from the last (a resume with a larger ``--steps`` re-stretches the cosine over the new total: a
    warm restart at ``from_step``). A checkpoint older than the history is taken to have finished its own steps."""
    schedule = [
        dict(s) for s in state.get("schedule") or ([{"from_step": 0, "steps": state["step"]}] if state["step"] else [])
    ]
    if not schedule or schedule[-1]["steps"] != steps:
        schedule.append({"from_step": state["step"], "steps": steps})
    return schedule


# --- checkpoint: safetensors for tensors, JSON for the rest
def save_checkpoint(directory: Path, model: Any, optimizer: Any, state: dict[str, Any]) -> None:
    from safetensors.torch import save_file

    tensors, scalars = {}, {}
    for pid, entry in optimizer.state_dict()["state"].items():
        for key, value in entry.items():
            if hasattr(value, "shape") and value.ndim > 0:
                tensors[f"{pid}.{key}"] = value.contiguous()
            else:
                scalars[f"{pid}.{key}"] = float(value)
    with write_checkpoint(directory) as tmp:  # complete or absent: written aside, then renamed
        save_file({k: v.contiguous() for k, v in model.state_dict().items()}, tmp / "model.safetensors")
        save_file(tensors, tmp / "optimizer.safetensors")
        (tmp / "state.json").write_text(json.dumps({**state, "optimizer_scalars": scalars}))


def load_checkpoint(directory: Path, model: Any, optimizer: Any) -> dict[str, Any]:
    import torch
    from safetensors.torch import load_file

    model.load_state_dict(load_file(directory / "model.safetensors"))
    state = json.loads((directory / "state.json").read_text())
    tensors = load_file(directory / "optimizer.safetensors")
    saved = optimizer.state_dict()
    entries: dict[int, dict[str, Any]] = {}
    for key, value in tensors.items():
        pid, name = key.split(".", 1)
        entries.setdefault(int(pid), {})[name] = value
    for key, value in state.pop("optimizer_scalars").items():
        pid, name = key.split(".", 1)
        entries.setdefault(int(pid), {})[name] = torch.tensor(value)
    saved["state"] = entries
    optimizer.load_state_dict(saved)
    return state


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
        losses = []
        with torch.no_grad():
            for start in range(0, len(val_frames), cfg.batch_size):
                sl = slice(start, start + cfg.batch_size)
                losses.append(
                    float(
                        sigmoid_loss(
                            model,
                            to_pixels(pixels_all[val_frames[sl]]),
                            val_caps[1][sl],
                            val_caps[2][sl],
                            bank.positives(val_frames[sl], val_caps[0][sl]),
                        )
                    )
                )
        model.train()
        return float(np.mean(losses))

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
                group["lr"] = _lr(step, cfg) * group["lr_scale"]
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
                    "lr": f"{_lr(step, cfg):.3g}",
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
