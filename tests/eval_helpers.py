"""Settings the evaluation tests share (tiny adapter widths, short-episode envs)."""

from __future__ import annotations

from tiny_checkpoints import POLICY_TYPES, TINY, TINY_LCLAA

__all__ = ["POLICY_TYPES", "TINY", "TINY_LCLAA", "short_env"]


def short_env(steps: int = 30, **overrides):
    """Evaluation env settings: 64x64 camera, episodes capped at ``steps`` control steps."""
    from lcla_data import schema
    from recorders.sim import EnvConfig

    return EnvConfig(
        **{"domain_randomization": False, "image_size": (64, 64), "episode_seconds": steps / schema.FPS, **overrides}
    )
