"""World benchmark: env steps/s and rendered frames/s next to raw MuJoCo on the same scene.

Targets (issue "world"): >= 5,000 env steps/s per core without rendering; >= 300 frames/s at 224x224
in the ``fast`` preset and >= 50% of the raw ``mj_step`` + ``Renderer`` limit. Issue "the env step, which
every rollout pays": with the default path hint (``path_hint="pursuit"``) >= 0.4 x raw ``mj_step`` (x the
env's substeps). The same env without the hint is shown beside it: the rest of the step, which bounds that
ratio. Medians of several repeats; the ratio to raw MuJoCo on the same trajectory is the target that fails
(``reporting``).
"""

import os
import statistics
import time

import mujoco
import numpy as np

from recorders.sim import make_env
from recorders.sim.controllers import heading_controller
from recorders.sim.mjcf import EGO_CAMERA

REPEATS = 5


def _median_rate(fn, n: int) -> float:
    return _median_rates([fn], n)[0]


def _median_rates(fns, n: int) -> list[float]:
    """Median rates of ``fns``, run in turn in each repeat so that they share the machine's load."""
    rates = [[] for _ in fns]
    for _ in range(REPEATS):
        for fn, out in zip(fns, rates, strict=True):
            t0 = time.perf_counter()
            fn(n)
            out.append(n / (time.perf_counter() - t0))
    return [statistics.median(r) for r in rates]


STEP_RATIO = 0.4  # env steps / raw mj_step x substeps, hint on (issue "the env step, which every rollout pays")


def test_env_step_and_render_throughput(bench):
    env = make_env("room_a", render_preset="fast", image_size=(224, 224))
    assert env.unwrapped.config.path_hint == "pursuit"  # the default world: the hint every rollout pays for
    unhinted = make_env("room_a", path_hint="none")
    obs, _ = env.reset(seed=0)
    state = {"obs": obs}

    trace: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (qpos, qvel, ctrl) before each step

    def env_steps(n, record=False):
        for _ in range(n):
            action = heading_controller(state["obs"])
            if record:
                trace.append((env.data.qpos.copy(), env.data.qvel.copy(), action * env.config.action_scale))
            obs, _, term, trunc, _ = env.step(action)
            state["obs"] = obs
            if term or trunc:
                state["obs"], _ = env.reset()

    def env_frames(n):
        for _ in range(n):
            env_steps(1)
            env.render()

    # Raw limit on the same compiled scene and the same trajectory (render cost depends on the view):
    # restore each recorded state, run the control step's physics substeps, render.
    env_steps(2000, record=True)
    model, data = env.model, mujoco.MjData(env.model)
    nstep = env.config.decimation * env.config.substeps
    renderer = mujoco.Renderer(model, 224, 224)
    cam = model.camera(EGO_CAMERA).id

    def raw(n, render):
        for i in range(n):
            qpos, qvel, ctrl = trace[i % len(trace)]
            data.qpos[:], data.qvel[:] = qpos, qvel
            data.ctrl[:] = np.clip(ctrl, -env.config.wheel_velocity_limit, env.config.wheel_velocity_limit)
            mujoco.mj_step(model, data, nstep=nstep)
            if render:
                renderer.update_scene(data, camera=cam)
                renderer.render()

    def raw_steps(n):
        raw(n, render=False)

    def raw_frames(n):
        raw(n, render=True)

    env.reset(seed=0)
    state["obs"], _ = env.reset(seed=0)

    def unhinted_steps(n):
        obs = state["unhinted"]
        for _ in range(n):
            obs, _, term, trunc, _ = unhinted.step(heading_controller(obs))  # same actions: the hint is not read
            if term or trunc:
                obs, _ = unhinted.reset()
        state["unhinted"] = obs

    def policy_calls(n):  # the loop's own policy, which both env rates include and the raw one does not
        obs = state["obs"]
        for _ in range(n):
            heading_controller(obs)

    env_frames(20)
    raw_frames(20)
    state["unhinted"], _ = unhinted.reset(seed=0)
    step_rate, raw_step_rate, unhinted_rate, policy_rate = _median_rates(
        [env_steps, raw_steps, unhinted_steps, policy_calls], 2000
    )
    frame_rate, raw_frame_rate = _median_rate(env_frames, 200), _median_rate(raw_frames, 200)
    renderer.close()
    env.close()
    unhinted.close()
    bench.row(
        "env steps/s (no render)",
        step_rate,
        "steps/s",
        baseline=raw_step_rate,
        baseline_name=f"raw mj_step x{nstep}",
        min_ratio=STEP_RATIO,
        target=">= 5,000 steps/s",
    )
    bench.row(
        "env steps/s, path_hint none",
        unhinted_rate,
        "steps/s",
        baseline=raw_step_rate,
        baseline_name=f"raw mj_step x{nstep}",
    )
    bench.note(
        f"the hint costs {1e6 / step_rate - 1e6 / unhinted_rate:.0f} us a step; the env without it "
        f"{1e6 / unhinted_rate - 1e6 / raw_step_rate:.0f} us beyond raw mj_step ({1e6 / raw_step_rate:.0f} us), "
        f"the loop's policy {1e6 / policy_rate:.0f} us of that; load average {os.getloadavg()[0]:.1f}"
    )
    bench.row(
        "env frames/s 224x224 fast",
        frame_rate,
        "frames/s",
        baseline=raw_frame_rate,
        baseline_name="raw step+render",
        min_ratio=0.5,
        target=">= 300 frames/s",
    )
    bench.finish()
