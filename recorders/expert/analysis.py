"""``lcla-expert-analysis``: how forgiving the frozen action heads are (paper Sec. latent analysis).

1. Empirical Lipschitz constant of each head ``act_from_latent(., d_z)`` over latents from real
   rollouts (paper: about 0.16 averaged over experts). Two estimates per tap: the largest ratio
   ``|f(z_i) - f(z_j)| / |z_i - z_j|`` over random pairs of rollout latents (a global lower bound), and
   the spectral norm of the head's Jacobian at rollout latents (local; max and mean).
2. Success rate with isotropic Gaussian noise ``N(0, sigma^2 I)`` added to the tap-256 latent at every
   step (paper: 100% / 88% / 75.5% at sigma 1 / 2 / 3).

    lcla-expert-analysis --episodes_per_goal 10 --output outputs/expert/analysis.json
"""

from __future__ import annotations

import json
import logging
import shlex
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from lcla_data.files import read_json
from recorders.sim.config import EnvConfig

from .evaluate import evaluate_policy
from .spec import PAPER_LIPSCHITZ_MEAN, PAPER_NOISE_SUCCESS_RATE

logger = logging.getLogger(__name__)

if TYPE_CHECKING:  # torch loads inside the functions, so `--help` does not import it
    from .network import FrozenExpert


@dataclass
class AnalysisConfig:
    """``lcla-expert-analysis`` settings. Most likely to change: ``checkpoint``, ``env.room``,
    ``episodes_per_goal``, ``output``."""

    checkpoint: Path | None = None  # expert directory or shipped name: v5, room_a (v1) (None: the newest shipped)
    env: EnvConfig = field(default_factory=lambda: EnvConfig(domain_randomization=False))  # rollouts' room
    rollout_episodes_per_goal: int = 3  # rollouts whose states give the latents for the Lipschitz estimate
    lipschitz_pairs: int = 20_000  # random latent pairs per tap
    jacobian_samples: int = 512  # latents at which the head's Jacobian is evaluated
    noise_tap: Literal[512, 256, 128] = 256  # tap receiving the noise (paper: d_z = 256)
    noise_sigmas: tuple[float, ...] = (0.0, 1.0, 2.0, 3.0)  # std of the latent noise, one evaluation each
    episodes_per_goal: int = 10  # noisy-latent evaluation episodes per goal (paper: 30)
    seed: int = 0  # seeds the latent pairs, the Jacobian samples and the noise
    output: Path = Path("outputs/expert/analysis.json")  # the report (JSON)
    update_card: bool = False  # also store the report in the checkpoint's config.json and rewrite its README.md


def rollout_states(
    expert: FrozenExpert, env: EnvConfig | str, episodes_per_goal: int, seed: int = 20_000
) -> np.ndarray:
    """States visited by the deterministic expert (every step of every episode), ``(T, obs_dim)``."""
    states: list[np.ndarray] = []

    def recording_policy(obs: np.ndarray) -> np.ndarray:
        states.append(obs.copy())
        return expert.act(obs)

    evaluate_policy(recording_policy, env, episodes_per_goal, seed=seed)
    return np.concatenate(states, axis=0)


def lipschitz(
    expert: FrozenExpert, states: np.ndarray, tap: int, pairs: int, jacobian_samples: int, rng: np.random.Generator
) -> dict[str, float]:
    import torch

    z = torch.as_tensor(expert.encode(states, tap))
    a = torch.as_tensor(expert.act_from_latent(z.numpy(), tap))
    i, j = rng.integers(0, len(z), size=(2, pairs))
    keep = i != j
    dz = (z[i[keep]] - z[j[keep]]).norm(dim=1)
    da = (a[i[keep]] - a[j[keep]]).norm(dim=1)
    ok = dz > 1e-6
    ratio = (da[ok] / dz[ok]).numpy()
    head = lambda v: expert.actor.act_from_latent(v, tap)  # noqa: E731
    idx = rng.choice(len(z), size=min(jacobian_samples, len(z)), replace=False)
    norms = []
    for k in idx:
        jac = torch.autograd.functional.jacobian(head, z[k].unsqueeze(0).clone()).reshape(expert.action_dim, tap)
        norms.append(float(torch.linalg.matrix_norm(jac, ord=2)))
    return {
        "pairwise_max": float(ratio.max()),
        "pairwise_median": float(np.median(ratio)),
        "jacobian_spectral_max": float(np.max(norms)),
        "jacobian_spectral_mean": float(np.mean(norms)),
        "latent_norm_mean": float(z.norm(dim=1).mean()),
        "latent_std_per_dim": float(z.std(dim=0).mean()),
        "num_latents": int(len(z)),
    }


def noisy_latent_policy(expert: FrozenExpert, tap: int, sigma: float, rng: np.random.Generator):
    def policy(obs: np.ndarray) -> np.ndarray:
        z = expert.encode(obs, tap)
        return expert.act_from_latent(z + rng.normal(0.0, sigma, size=z.shape).astype(np.float32), tap)

    return policy


def run_analysis(cfg: AnalysisConfig) -> dict[str, Any]:
    import torch

    from .checkpoint import check_observation_env, load_expert

    torch.set_num_threads(1)
    rng = np.random.default_rng(cfg.seed)
    expert = load_expert(cfg.checkpoint, tap=cfg.noise_tap)
    check_observation_env(expert, cfg.env)
    t0 = time.time()
    states = rollout_states(expert, cfg.env, cfg.rollout_episodes_per_goal)
    lip = {
        str(tap): lipschitz(expert, states, tap, cfg.lipschitz_pairs, cfg.jacobian_samples, rng)
        for tap in expert.latent_taps
    }
    noise = {}
    for sigma in cfg.noise_sigmas:
        policy = noisy_latent_policy(expert, cfg.noise_tap, sigma, np.random.default_rng(cfg.seed + 1))
        result = evaluate_policy(policy, cfg.env, cfg.episodes_per_goal, seed=10_000)
        noise[str(sigma)] = {k: result.overall[k] for k in ("success_rate", "spl", "collision_rate")}
    return {
        "command": shlex.join(["lcla-expert-analysis", *sys.argv[1:]]),
        "checkpoint": expert.config.get("source"),
        "room": cfg.env.room,
        "config": json.loads(json.dumps(asdict(cfg), default=str)),
        "lipschitz": lip,
        "latent_noise": {"tap": cfg.noise_tap, "episodes_per_goal": cfg.episodes_per_goal, "by_sigma": noise},
        "paper": {"lipschitz_mean_over_experts": PAPER_LIPSCHITZ_MEAN, "noise_success_rate": PAPER_NOISE_SUCCESS_RATE},
        "seconds": round(time.time() - t0, 1),
    }


def format_table(report: dict[str, Any]) -> str:
    lines = [
        "Lipschitz constant of the frozen action head (over rollout latents)",
        f"{'tap':>5} {'pair max':>9} {'pair med':>9} {'jac max':>8} {'jac mean':>9} {'|z| mean':>9}",
    ]
    for tap, m in report["lipschitz"].items():
        lines.append(
            f"{tap:>5} {m['pairwise_max']:9.4f} {m['pairwise_median']:9.4f} "
            f"{m['jacobian_spectral_max']:8.4f} {m['jacobian_spectral_mean']:9.4f} "
            f"{m['latent_norm_mean']:9.2f}"
        )
    noise = report["latent_noise"]
    lines += [
        "",
        f"Success under latent noise at tap {noise['tap']} ({noise['episodes_per_goal']} episodes/goal)",
        f"{'sigma':>6} {'SR':>6} {'SPL':>6} {'coll':>6} {'paper SR':>9}",
    ]
    paper = report["paper"]["noise_success_rate"]
    for sigma, m in noise["by_sigma"].items():
        ref = paper.get(str(int(float(sigma))), None) if float(sigma) > 0 else None
        lines.append(
            f"{float(sigma):6.1f} {m['success_rate']:6.3f} {m['spl']:6.3f} {m['collision_rate']:6.3f} "
            f"{'' if ref is None else f'{ref:.3f}':>9}"
        )
    return "\n".join(lines)


def analyse(cfg: AnalysisConfig) -> dict[str, Any]:
    """Run the analysis, write ``cfg.output`` and, with ``update_card``, store it with the checkpoint."""
    from .checkpoint import CONFIG_NAME, ExpertCheckpointError, checkpoint_dir

    directory = checkpoint_dir(cfg.checkpoint)
    report = run_analysis(cfg)
    cfg.output.parent.mkdir(parents=True, exist_ok=True)
    cfg.output.write_text(json.dumps(report, indent=2) + "\n")
    logger.info("%s\nwrote %s", format_table(report), cfg.output)
    if cfg.update_card:
        from hub_cards.expert import write_card

        config = read_json(directory / CONFIG_NAME, "expert checkpoint config", ExpertCheckpointError)
        config["analysis"] = {**report, "table": format_table(report)}
        (directory / CONFIG_NAME).write_text(json.dumps(config, indent=2, sort_keys=True) + "\n")
        write_card(directory)
        logger.info("updated %s and its README.md", directory / CONFIG_NAME)
    return report


def main(argv: list[str] | None = None) -> None:
    from lcla_data.cli import run_cli

    run_cli("expert-analysis", AnalysisConfig, analyse, argv)


if __name__ == "__main__":
    main()
