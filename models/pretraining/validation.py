"""How a pretraining run is validated on its held-out corpus rooms: the sigmoid loss on a fixed draw of their
frames and captions (``validation_loss``), and the probe's task on them (``label_ranking_set``, ``label_top1``:
rank "Go to the {label}" over the room's labels for frames whose main object is central)."""

from __future__ import annotations

from typing import Any

import numpy as np

from .objective import CaptionBank, frame_label, main_within, sigmoid_loss, to_pixels

CENTRAL = (0.02, 0.12)  # validation top-1 frames: as the probe's (>= 2 %, +- 0.12 of the middle)


def label_ranking_set(
    records: list[dict[str, Any]], frames: np.ndarray, tokenizer: Any, max_length: int
) -> tuple[np.ndarray, Any, Any, list[np.ndarray]] | None:
    """The held-out frames whose main object is visible and central (``CENTRAL``), with "Go to the {label}" for
    every target label of their room, tokenised: what ``label_top1`` ranks (the probe's task on corpus rooms)."""
    from recorders.sim.procedural import procedural_room

    chosen, truth, room_labels = [], [], {}
    for f in frames:
        r = records[f]
        if frame_label(r) is None or not main_within(r, CENTRAL):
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


def validation_loss(
    model: Any, pixels_all: Any, frames: np.ndarray, captions: Any, bank: CaptionBank, batch_size: int
) -> float:
    """The mean sigmoid loss over ``frames`` in batches of ``batch_size``, each frame with its drawn caption
    (``captions``: ``CaptionBank.draw``'s ids, input_ids, attention_mask)."""
    import torch

    losses = []
    with torch.no_grad():
        for start in range(0, len(frames), batch_size):
            sl = slice(start, start + batch_size)
            losses.append(
                float(
                    sigmoid_loss(
                        model,
                        to_pixels(pixels_all[frames[sl]]),
                        captions[1][sl],
                        captions[2][sl],
                        bank.positives(frames[sl], captions[0][sl]),
                    )
                )
            )
    return float(np.mean(losses))
