"""What one pretraining step sees and minimises: SigLIP's sigmoid loss over batches of a few rooms' frames.

``draw_frames`` picks a batch of ``rooms_per_batch`` rooms (a frame's negatives are then mostly the other objects
of its own room); ``CaptionBank`` draws one caption per frame and says which captions are a frame's positives (its
own, and every phrasing of its main object's label: ``frame_label``); ``sigmoid_loss`` is SigLIP's pairwise loss
(Zhai et al. 2023) on them, the images first made SigLIP's input by ``to_pixels``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

LABELLED = (0.02, 0.15)  # a frame is labelled when its main object covers >= 2 % and its centre is +- 0.15 of middle
LABEL_TEMPLATES = ("{noun}", "Go to the {noun}", "Navigate to the {noun}", "Find the {noun}")  # a label's phrasings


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


def main_within(record: dict[str, Any], bounds: tuple[float, float]) -> bool:
    """Whether a frame's main object covers at least ``bounds[0]`` of it with its centre within ``bounds[1]`` of the
    middle."""
    main = next((v for v in record["visible"] if v["name"] == record["main"]), None)
    return main is not None and main["fraction"] >= bounds[0] and abs(main["column"] - 0.5) <= bounds[1]


def frame_label(record: dict[str, Any]) -> str | None:
    """The label of a frame's main object ("red armchair", the second of its captions: ``corpus.captions_for``)
    when that object is central and not tiny (``LABELLED``), else None: a label is what the frame shows."""
    captions = record["captions"]
    return captions[1] if len(captions) == 4 and main_within(record, LABELLED) else None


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
