"""One offscreen renderer for many envs of one room: one GL context and one upload of the room's assets, where each
env's own ``env.render()`` would create its own (``recorders.runner.run_episodes`` draws every env with it)."""

from __future__ import annotations

from typing import Any

import numpy as np


class EgoRenderer:
    """One offscreen renderer for every env of one ``EnvConfig``: one GL context and one upload of the room's
    meshes and textures (a ``mujoco.Renderer`` costs about 0.3 s to create on llvmpipe), where each env's
    own ``env.render()`` would create its own.

    ``render(env, out)`` rebuilds the scene from *that env's* model and data (``mjv_updateScene``) before
    drawing its ego camera, so per-episode light levels, camera heights and object colours are the env's own;
    the pixels equal ``env.render()``'s (tested). Valid for envs compiled from the same MJCF only (the
    uploaded assets are the first env's): ``make_envs`` gives such a set.

    ``shared=True``: ``render`` may be called from several threads (``run_episodes(workers=...)``): one at a
    time under a lock, the GL context made current for the call and released after it (an EGL context is
    current in one thread at a time). One context for all threads by default: a second context costs its
    0.2-0.3 s and a second set of llvmpipe rasteriser threads (``run_episodes(renderers="per_worker")`` makes one
    per worker thread, current in that thread, no lock: docs/eval.md measures both)."""

    def __init__(self, env: Any, shared: bool = False):
        import sys
        import threading

        import mujoco

        self._mujoco = mujoco
        height, width = env.config.image_size
        self._renderer = mujoco.Renderer(env.model, height, width)
        self._option = mujoco.MjvOption()
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = env.scene.camera
        self.shape = (height, width, 3)
        # mujoco.Renderer's EGL context, released after each shared render (other backends rebind per call).
        context = getattr(self._renderer, "_gl_context", None)
        egl = sys.modules.get("mujoco.egl")
        self._context = context if shared and egl is not None and isinstance(context, egl.GLContext) else None
        self._lock = threading.Lock() if shared else None
        if self._context is not None:
            self._release()

    def _release(self) -> None:
        """Leave no GL context current in this thread (so that another thread may make it current)."""
        from mujoco.egl import EGL, EGL_DISPLAY

        EGL.eglMakeCurrent(EGL_DISPLAY, EGL.EGL_NO_SURFACE, EGL.EGL_NO_SURFACE, EGL.EGL_NO_CONTEXT)

    def render(self, env: Any, out: np.ndarray | None = None) -> np.ndarray:
        """``env``'s ego camera image, (H, W, 3) uint8, written into ``out`` when given."""
        if self._lock is None:
            return self._draw(env, out)
        with self._lock:
            try:
                return self._draw(env, out)
            finally:
                if self._context is not None:
                    self._release()

    def _draw(self, env: Any, out: np.ndarray | None) -> np.ndarray:
        mj = self._mujoco
        mj.mjv_updateScene(
            env.model, env.data, self._option, None, self._camera, mj.mjtCatBit.mjCAT_ALL, self._renderer.scene
        )
        return self._renderer.render(out=out)

    def close(self) -> None:
        self._renderer.close()
