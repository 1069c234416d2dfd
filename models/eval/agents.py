"""What ``lcla-eval`` drives the envs with: a trained lcla policy (lclaa, pela, lcbc), or the privileged expert
(``recorders.agents.StateAgent``).

``PolicyAgent`` runs a policy's own deployment path (its frozen backbone's slow CPU layers rewritten to equal
faster forms by ``models.eval.inference.speed_up_backbone``, unless ``fast_backbone=False``, ``lcla-eval
--fast_backbone=false``) split into its three timed stages: one batched backbone call on the rendered images
(``backbone``), the adapter (``adapter``: ``policy.predict``) and the action head (``head``: the frozen expert
head for LCLAA / PELA, the clamp of LCBC's own MLP output, whose MLP is counted inside ``predict``). Per-step
milliseconds are the stage's time per call, one call per env step of the batch. ``analyse`` gives, per row,
LCLAA's patch weights alpha and the latent error ||z_hat - z|| against the expert's z of the privileged state
(analysis only: the action never sees it).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from recorders.agents import Observation, StageTimer, StateAgent

from .checkpoints import CheckedPolicy, check_policy, resolve_checkpoint

__all__ = ["PolicyAgent", "StateAgent", "resolve_checkpoint"]

logger = logging.getLogger(__name__)


class PolicyAgent:
    """A trained lcla policy from its ``pretrained_model`` directory (or an already built policy).

    ``fast_backbone`` (default): the backbone's layers in the eval-time forms of ``models.eval.inference`` (the
    same function to float rounding) and its ``encode_images`` shortcuts; ``False``: transformers' own modules
    and the backbone's own ``encode_images``, untouched."""

    uses_images = True
    thread_safe = True  # run_episodes(workers=2) may call act/analyse from two threads (one env group each)

    def __init__(self, policy: Any, name: str | None = None, fast_backbone: bool = True):
        import threading

        import torch

        from .inference import speed_up_backbone  # lazy: torch

        self.policy = policy.eval()
        self.name = name or policy.name
        self.fast_backbone = fast_backbone
        if fast_backbone:
            speed_up_backbone(policy.backbone)  # the same function to float rounding, faster on CPU
        self.timer = StageTimer()
        self._local = threading.local()  # per thread: the latest outputs, for analyse
        self._lock = threading.Lock()  # the timer's sums
        self._torch = torch
        self._reads_pooled_image = getattr(policy, "reads_pooled_image", True)

    @classmethod
    def from_pretrained(
        cls,
        path: str | Path,
        device: str = "cpu",
        backbone: str | None = None,
        checked: CheckedPolicy | None = None,
        fast_backbone: bool = True,
    ) -> PolicyAgent:
        """Load the checkpoint at ``path`` with lerobot's loader, after ``models.eval.checkpoints.check_policy``
        (or the ``CheckedPolicy`` it already gave); ``backbone`` overrides the recorded one."""
        from lerobot.policies.factory import get_policy_class

        checked = checked or check_policy(str(path), device, backbone)
        if checked.kind != "lcla":
            raise ValueError(
                f"{checked.path}: a {checked.kind} policy; expected an lcla checkpoint (lclaa, pela, lcbc)"
            )
        policy = get_policy_class(checked.config.type).from_pretrained(checked.directory, config=checked.config)
        return cls(policy.to(device), fast_backbone=fast_backbone)

    def reset(self) -> None:
        self.policy.reset()

    def act(self, obs: Observation) -> np.ndarray:
        from .inference import encode_images  # lazy: torch

        torch, policy = self._torch, self.policy
        with torch.no_grad():
            t0 = time.perf_counter()
            images = torch.from_numpy(obs.images)
            if self.fast_backbone:
                patches, image_pooled = encode_images(policy.backbone, images, pooled=self._reads_pooled_image)
            else:
                patches, image_pooled = policy.backbone.encode_images(images)
            text, text_pooled = policy.encode_text(obs.prompts)
            t1 = time.perf_counter()
            outputs = policy.predict(
                {"patches": patches, "image_pooled": image_pooled, "text": text, "text_pooled": text_pooled}
            )
            t2 = time.perf_counter()
            action = policy.action_from_outputs(outputs)
            t3 = time.perf_counter()
        with self._lock:
            timer = self.timer
            timer.seconds["backbone"] += t1 - t0
            timer.seconds["adapter"] += t2 - t1
            timer.seconds["head"] += t3 - t2
            timer.calls += 1
            timer.rows += len(obs.prompts)
        policy.last_alpha = outputs.get("alpha")
        self._local.last = outputs
        return action.float().cpu().numpy()

    def analyse(self, obs: Observation) -> list[dict[str, np.ndarray]]:
        """Per row: ``alpha`` (N patch weights) and ``latent_error`` ||z_hat - z|| where the policy has them."""
        torch, policy, out = self._torch, self.policy, getattr(self._local, "last", {})
        rows: list[dict[str, np.ndarray]] = [{} for _ in obs.prompts]
        if out.get("alpha") is not None:
            alpha = out["alpha"].float().cpu().numpy()
            for i, row in enumerate(rows):
                row["alpha"] = alpha[i]
        if "z_hat" in out and policy.expert is not None:
            with torch.no_grad():
                z = policy.expert.encode(torch.from_numpy(obs.states).to(out["z_hat"].device))
            error = torch.linalg.vector_norm(out["z_hat"].float() - z.float(), dim=-1).cpu().numpy()
            for i, row in enumerate(rows):
                row["latent_error"] = np.float32(error[i])
        return rows

    def parameter_counts(self) -> dict[str, int]:
        adapter = self.policy.num_adapter_parameters()
        backbone = sum(p.numel() for p in self.policy.backbone.model.parameters())
        return {"adapter": adapter, "backbone": backbone, "total": adapter + backbone}
