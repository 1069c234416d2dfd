"""Folding a frame's camera views into the batch (paper: four augmented views per frame, 52k -> 260k).

LeRobot sees ``observation.images.ego`` and ``observation.images.ego_aug0..3`` as five cameras of one
frame; to the adapters they are five independent samples with the same targets. ``fold_views`` stacks
the views' features along the batch axis (view-major) and repeats every per-frame target to match.

A batch may carry a view's backbone features instead of (or beside) its images, as the embedding cache
gives them: ``<image key>.patches`` (B, N, D_img) and ``<image key>.pooled`` (B, D); and the task's text
features as ``task.text`` (B, D_txt) and ``task.text_pooled`` (B, D). Those are used as they are.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

PATCHES_SUFFIX, POOLED_SUFFIX = ".patches", ".pooled"
TEXT_KEY, TEXT_POOLED_KEY = "task.text", "task.text_pooled"


def patches_key(image_key: str) -> str:
    return image_key + PATCHES_SUFFIX


def pooled_key(image_key: str) -> str:
    return image_key + POOLED_SUFFIX


def present_views(batch: dict, image_keys: Sequence[str]) -> list[str]:
    """The keys of ``image_keys`` whose images or cached features are in ``batch``, in order."""
    return [k for k in image_keys if k in batch or patches_key(k) in batch]


def fold_views(
    per_view: list[dict[str, torch.Tensor]], targets: dict[str, torch.Tensor]
) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor], torch.Tensor]:
    """``per_view``: one feature dict per view, all of batch size B. Returns the features stacked view-major
    (V*B rows), each target repeated V times, and ``sample_ids`` (V*B,): the frame row of every sample."""
    if not per_view:
        raise ValueError("fold_views: no view to fold")
    views, n = len(per_view), next(iter(per_view[0].values())).shape[0]
    features = {name: torch.cat([f[name] for f in per_view], dim=0) for name in per_view[0]}
    repeated = {k: v.repeat(views, *([1] * (v.ndim - 1))) for k, v in targets.items()}
    sample_ids = torch.arange(n, device=features[next(iter(features))].device).repeat(views)
    return features, repeated, sample_ids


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
