"""World benchmark: env steps/s and rendered frames/s next to raw MuJoCo on the same scene.

Targets (issue "world"): >= 5,000 env steps/s per core without rendering; >= 300 frames/s at 224x224
in the ``fast`` preset and >= 50% of the raw ``mj_step`` + ``Renderer`` limit. Medians of several
repeats; the ratio to raw MuJoCo on the same trajectory is the target that fails (``reporting``).
"""

import statistics
import time

import mujoco
import numpy as np

from recorders.sim import make_env
from recorders.sim.controllers import heading_controller
from recorders.sim.mjcf import EGO_CAMERA

REPEATS = 5


def _median_rate(fn, n: int) -> float:
    rates = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        fn(n)
        rates.append(n / (time.perf_counter() - t0))
    return statistics.median(rates)


def test_env_step_and_render_throughput(bench):
    env = make_env("room_a", render_preset="fast", image_size=(224, 224))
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
    env_frames(20)
    raw_frames(20)
    step_rate, raw_step_rate = _median_rate(env_steps, 2000), _median_rate(raw_steps, 2000)
    frame_rate, raw_frame_rate = _median_rate(env_frames, 200), _median_rate(raw_frames, 200)
    renderer.close()
    env.close()
    bench.row("env steps/s (no render)", step_rate, "steps/s", baseline=raw_step_rate,
              baseline_name=f"raw mj_step x{nstep}", target=">= 5,000 steps/s")
    bench.row("env frames/s 224x224 fast", frame_rate, "frames/s", baseline=raw_frame_rate,
              baseline_name="raw step+render", min_ratio=0.5, target=">= 300 frames/s")
    bench.finish()
