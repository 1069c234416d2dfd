"""Settings the evaluation tests share (tiny adapter widths, short-episode envs)."""

from __future__ import annotations

# Adapter widths small enough for 2 busy CPU cores (as tests/policies/conftest.py).
TINY_LCLAA = {"hidden_dim": 32, "num_heads": 2, "num_queries": 2, "num_blocks": 1, "score_hidden_dim": 32}
TINY = {"lclaa": TINY_LCLAA, "lcbc": {**TINY_LCLAA, "encoder_dim": 32, "head_hidden_dim": 16},
        "pela": {"hidden_dims": [64, 64]}}
POLICY_TYPES = ("lclaa", "pela", "lcbc")


def short_env(steps: int = 30, **overrides):
    """Evaluation env settings: 64x64 camera, episodes capped at ``steps`` control steps."""
    from lcla_data import schema
    from recorders.sim import EnvConfig

    return EnvConfig(**{"domain_randomization": False, "image_size": (64, 64), "episode_seconds": steps / schema.FPS,
                        **overrides})
