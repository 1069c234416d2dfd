"""The agents the runner steps (``recorders.runner.run_episodes``) and what they see.

``Observation``: the rendered camera images (B, H, W, 3) uint8, the prompts and the privileged states (B, 159).
Image policies never read the states; the runner hands them to the agent's ``analyse`` hook only (LCLAA's
||z_hat - z||, for analysis). ``Agent``: the protocol every agent follows (``StateAgent`` here,
``models.eval.agents.PolicyAgent`` for image policies). ``StateAgent``: a policy on the privileged 159-d state (the
expert, the scripted baseline). ``StageTimer``: the inference seconds every agent keeps. ``FixedRowsAgent``:
``lcla-eval --exact_batching``, every call on the same number of rows.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np


@dataclass
class Observation:
    images: np.ndarray | None  # (B, H, W, 3) uint8 ego camera, None for state agents
    prompts: list[str]
    states: np.ndarray  # (B, 159) privileged state: state agents act on it, image agents never read it


class Agent(Protocol):
    name: str
    uses_images: bool

    def reset(self) -> None: ...

    def act(self, obs: Observation) -> np.ndarray: ...  # (B, 2) actions in [-1, 1]

    def analyse(self, obs: Observation) -> list[dict[str, np.ndarray]]: ...  # per row, after act


STAGES = ("backbone", "adapter", "head")


class StageTimer:
    """Accumulated seconds per inference stage and the number of calls (batched steps) and rows (env steps)."""

    def __init__(self) -> None:
        self.seconds = dict.fromkeys(STAGES, 0.0)
        self.calls = 0
        self.rows = 0

    def per_call_ms(self) -> dict[str, float]:
        n = max(self.calls, 1)
        out = {k: 1e3 * v / n for k, v in self.seconds.items()}
        out["total"] = sum(out.values())
        return out


# ``lcla-eval --exact_batching``: every agent call runs on exactly this many rows (the live envs' rows, then
# copies of the first to fill the chunk; more live rows split into chunks of it), so a row's GEMMs, convolutions
# and attention always see the same shapes and kernels, on any CPU and BLAS, whatever num_envs or workers is.
EXACT_BATCH_ROWS = 8


class FixedRowsAgent:
    """``agent`` called on chunks of exactly ``rows`` rows: ``act`` pads the observation with copies of its first
    row and drops the padding's actions; ``analyse`` returns the rows of the same padded calls.

    Why: a BLAS library picks its kernel (blocking, vector width, reduction order) from the matrix shapes, so a
    row rounds differently alone than inside a batch of 4 (actions differ by ~1e-8, paths by up to a few %). With
    the shapes fixed, the only thing that changes between ``num_envs`` is the row's position and its neighbours,
    which a row-wise operator never reads (``rows_are_independent`` probes exactly this on the whole forward).
    The cost is the padding: at ``num_envs`` = ``rows`` none, at one env ``rows`` x the per-row work."""

    def __init__(self, agent: Any, rows: int = EXACT_BATCH_ROWS):
        if rows < 1:
            raise ValueError(f"rows: expected >= 1, found {rows}")
        self.agent, self.rows = agent, rows
        self._analysis: dict[int, list[dict[str, np.ndarray]]] = {}  # per thread: the latest call's rows

    def __getattr__(self, name: str) -> Any:  # name, uses_images, timer, parameter_counts, model, ...
        return getattr(self.agent, name)

    def chunks(self, obs: Observation) -> list[tuple[Observation, int]]:
        """(observation of exactly ``rows`` rows, how many of them are live) per chunk of ``obs``."""
        out = []
        for start in range(0, len(obs.prompts), self.rows):
            live = min(self.rows, len(obs.prompts) - start)
            pick = np.arange(start, start + self.rows)
            pick[live:] = start  # the chunk's first row fills the rest
            out.append(
                (
                    Observation(
                        images=None if obs.images is None else obs.images[pick],
                        prompts=[obs.prompts[i] for i in pick],
                        states=obs.states[pick],
                    ),
                    live,
                )
            )
        return out

    def act(self, obs: Observation) -> np.ndarray:
        import threading

        actions, analysis = [], []
        for chunk, live in self.chunks(obs):
            actions.append(np.asarray(self.agent.act(chunk))[:live])
            analysis += self.agent.analyse(chunk)[:live]
        self._analysis[threading.get_ident()] = analysis
        return np.concatenate(actions)

    def analyse(self, obs: Observation) -> list[dict[str, np.ndarray]]:
        import threading

        return self._analysis.pop(threading.get_ident())


def rows_are_independent(agent: Any, obs: Observation, rows: int = EXACT_BATCH_ROWS) -> bool:
    """Whether ``agent``'s actions for a row are the same bits wherever the row sits in a call of ``rows`` rows and
    whatever its neighbours are (``obs`` needs at least 2 rows): what ``FixedRowsAgent`` relies on. Checked on
    the agent's whole forward (backbone, text, adapter, head), not on one layer."""
    n = len(obs.prompts)
    if not 2 <= n <= rows:
        raise ValueError(f"obs: expected 2 to {rows} rows to compare, found {n}")

    def call(order: np.ndarray) -> np.ndarray:
        pick = np.resize(order, rows)
        chunk = Observation(
            images=None if obs.images is None else obs.images[pick],
            prompts=[obs.prompts[i] for i in pick],
            states=obs.states[pick],
        )
        return np.asarray(agent.act(chunk))

    base = call(np.arange(n))  # row i at position i
    shifted = call(np.roll(np.arange(n), 1))  # row i at position i + 1 (the last row first): other neighbours
    alone = call(np.zeros(1, int))  # row 0 beside copies of itself only
    return bool(
        np.array_equal(base[: n - 1], shifted[1:n])
        and np.array_equal(base[n - 1], shifted[0])
        and np.array_equal(base[0], alone[0])
    )


class StateAgent:
    """A policy on the privileged 159-d state: the expert (the paper's upper bound), or any
    ``(N, 159) -> (N, 2)`` function (the scripted baseline, the expert with a perturbed latent)."""

    uses_images = False

    def __init__(self, fn: Callable[[np.ndarray], np.ndarray], name: str, parameters: int = 0):
        self.fn, self.name, self.parameters = fn, name, parameters
        self.timer = StageTimer()

    @classmethod
    def expert(cls, checkpoint: str | Path | None = None) -> StateAgent:
        from recorders.expert import load_expert

        expert = load_expert(checkpoint)
        agent = cls(expert.act, "expert", sum(p.numel() for p in expert.actor.parameters()))
        agent.model = expert
        return agent

    def reset(self) -> None:
        pass

    def act(self, obs: Observation) -> np.ndarray:
        t0 = time.perf_counter()
        action = self.fn(obs.states)
        self.timer.seconds["head"] += time.perf_counter() - t0
        self.timer.calls += 1
        self.timer.rows += len(obs.states)
        return action

    def analyse(self, obs: Observation) -> list[dict[str, np.ndarray]]:
        return [{} for _ in obs.prompts]

    def parameter_counts(self) -> dict[str, int]:
        return {"adapter": self.parameters, "backbone": 0, "total": self.parameters}
