"""Episode metrics: the one implementation of SPL and of SR / SPL / collision / timeout aggregation.

The env (``recorders.sim.env``) scores each episode with ``spl``; ``lcla-expert-eval`` and ``lcla-eval``
(``models.eval``) both turn finished episodes into records with ``episode_record`` and aggregate them
with ``summarise``.

SPL (Anderson et al. 2018): ``S * L / max(P, L)`` with S success (0/1), L the shortest path length (the
exact geodesic) and P the path driven: 0 for a failure, at most 1 (a path shorter than L counts as L).
SoftSPL (Habitat's ``soft_spl``): the same with S replaced by the progress ``max(0, 1 - d_T / L)``, d_T the
exact geodesic from the final position to the success disc (``distance_to_goal``, metres, 0 on success).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

# What a finished episode's ``info`` carries and every record keeps (floats; bools as 0/1).
EPISODE_KEYS = ("is_success", "spl", "collision", "timeout", "episode_steps", "path_length", "shortest_path_length")
# Habitat's ObjectNav extras (Batra et al. 2020), where the env reports the end-of-episode geodesic distance.
EXTRA_EPISODE_KEYS = ("final_geodesic_distance",)
SUMMARY_KEYS = ("success_rate", "spl", "collision_rate", "timeout_rate", "mean_steps", "episodes")
EXTRA_SUMMARY_KEYS = ("soft_spl", "distance_to_goal")


def spl(success: bool | float, shortest_path_length: float, path_length: float) -> float:
    """``S * L / max(P, L)``: 0 on failure, capped at 1; a success with L = 0 (started inside) scores 1."""
    if not success:
        return 0.0
    if shortest_path_length <= 0:
        return 1.0
    return float(shortest_path_length / max(path_length, shortest_path_length))


def episode_record(info: Mapping[str, Any]) -> dict[str, float]:
    """The metric fields of a finished episode's final ``info``; SPL recomputed with ``spl``."""
    missing = [k for k in EPISODE_KEYS if k not in info and k != "spl"]
    if missing:
        raise KeyError(f"episode info: missing {missing}; expected the final step's info of a finished episode")
    record = {k: float(info[k]) for k in EPISODE_KEYS if k != "spl"}
    record["spl"] = spl(record["is_success"], record["shortest_path_length"], record["path_length"])
    record.update({k: float(info[k]) for k in EXTRA_EPISODE_KEYS if k in info})
    return record


def soft_spl(shortest_path_length: float, path_length: float, final_distance: float) -> float:
    """Habitat's SoftSPL: ``max(0, 1 - d_T / L) * L / max(P, L)`` (1 for L = 0)."""
    if shortest_path_length <= 0:
        return 1.0
    progress = max(0.0, 1.0 - final_distance / shortest_path_length)
    return float(progress * shortest_path_length / max(path_length, shortest_path_length))


def summarise(episodes: Iterable[Mapping[str, Any]]) -> dict[str, float]:
    """Means over episode records: SR, SPL, collision and timeout rates, mean length, and the count.

    Each record needs ``is_success``, ``collision``, ``timeout``, ``episode_steps`` and either ``spl`` or
    the two path lengths (then SPL is computed here, with the same edge cases)."""
    episodes = list(episodes)

    def mean(values: list[float]) -> float:
        return float(sum(values) / len(values)) if values else math.nan

    spls = [
        float(e["spl"]) if "spl" in e else spl(e["is_success"], e["shortest_path_length"], e["path_length"])
        for e in episodes
    ]
    extras = {}
    if episodes and all("final_geodesic_distance" in e for e in episodes):
        extras = {
            "soft_spl": mean(
                [soft_spl(e["shortest_path_length"], e["path_length"], e["final_geodesic_distance"]) for e in episodes]
            ),
            "distance_to_goal": mean([float(e["final_geodesic_distance"]) for e in episodes]),
        }
    return {
        "success_rate": mean([float(e["is_success"]) for e in episodes]),
        "spl": mean(spls),
        "collision_rate": mean([float(e["collision"]) for e in episodes]),
        "timeout_rate": mean([float(e["timeout"]) for e in episodes]),
        "mean_steps": mean([float(e["episode_steps"]) for e in episodes]),
        "episodes": len(episodes),
        **extras,
    }
