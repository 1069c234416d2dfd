"""Folding a frame's camera views into the batch (paper: four augmented views per frame, 52k -> 260k).

LeRobot sees ``observation.images.ego`` and ``observation.images.ego_aug0..3`` as five cameras of one
frame; to the adapters they are five independent samples with the same targets. ``fold_views`` stacks
them along the batch axis and repeats every per-frame target and the task to match.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch


def fold_views(
    batch: dict, image_keys: Sequence[str], repeat_keys: Sequence[str], task_key: str = "task"
) -> tuple[torch.Tensor, dict[str, torch.Tensor], list[str], torch.Tensor]:
    """Returns ``(images (V*B, 3, H, W), {key: target repeated V times}, tasks (V*B), sample_ids (V*B))``.

    Views are stacked view-major (all frames of view 0, then view 1, ...); ``sample_ids[k]`` is the frame
    row sample ``k`` came from. Keys in ``image_keys`` missing from the batch are skipped; at least one
    must be present.
    """
    present = [k for k in image_keys if k in batch]
    if not present:
        raise KeyError(f"batch: none of the camera keys {list(image_keys)} is present; found {sorted(batch)}")
    images = torch.cat([batch[k] for k in present], dim=0)
    views = len(present)
    n = batch[present[0]].shape[0]
    targets = {k: batch[k].repeat(views, *([1] * (batch[k].ndim - 1))) for k in repeat_keys}
    tasks = list(task_list(batch, n, task_key)) * views
    sample_ids = torch.arange(n, device=images.device).repeat(views)
    return images, targets, tasks, sample_ids


def task_list(batch: dict, n: int, task_key: str = "task") -> list[str]:
    """The batch's task strings as a list of length ``n`` (a lone string is broadcast)."""
    if task_key not in batch:
        raise KeyError(f"batch: missing {task_key!r} (the language instruction); found keys {sorted(batch)}")
    tasks = batch[task_key]
    if isinstance(tasks, str):
        return [tasks] * n
    tasks = list(tasks)
    if len(tasks) != n:
        raise ValueError(f"batch[{task_key!r}]: expected {n} task strings, found {len(tasks)}")
    return tasks
