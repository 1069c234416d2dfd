"""Static-scene geometry derived once per room: the 2D occupancy map and the K obstacle clusters. (Shortest
paths for SPL, random starts and the planner are exact, over obstacle polygons: ``geodesic.py``.)

* Occupancy (App. "Obstacle clustering"): a grid of ``occupancy_cell`` metres over the bounds plus a
  margin (so the walls are inside it). A cell is occupied when a vertical MuJoCo ray from
  ``obstacle_height`` down to the floor hits a static obstacle geom; MuJoCo's own geometry is the
  source of truth, so rotated or compound parts need no special cases.
* Clusters: scikit-learn's ``KMeans`` (fixed seed) over the occupied cell centres, sorted by (x, y) so
  the order is stable across platforms and label permutations.

Results are cached in memory and on disk (``$LCLA_CACHE_DIR`` or ``~/.cache/lcla``) keyed by the
spec's digest and the config fields that affect them, as ``.npz`` files read with
``allow_pickle=False``.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from .config import EnvConfig
from .mjcf import OBSTACLE
from .room_spec import RoomSpec

GRID_MARGIN = 0.5  # m beyond the bounds, to include the walls


@dataclass(frozen=True)
class StaticMap:
    origin: np.ndarray  # (2,) world (x, y) of cell (0, 0)'s centre
    cell: float
    occupied: np.ndarray  # (H, W) bool, row = y index, col = x index
    clusters: np.ndarray  # (K, 2) obstacle cluster centres, world frame


def cache_dir() -> Path:
    """Where per-room derived geometry is cached: ``$LCLA_CACHE_DIR/static_maps`` (``~/.cache/lcla``)."""
    return Path(os.environ.get("LCLA_CACHE_DIR", Path.home() / ".cache" / "lcla")) / "static_maps"


def cache_key(fields: dict) -> str:
    """A short stable hash of the fields that decide a cached result (the room's digest among them)."""
    return hashlib.sha256(json.dumps(fields, sort_keys=True).encode()).hexdigest()[:24]


def cached_arrays(path: Path, keys: tuple[str, ...], compute: Callable[[], dict[str, np.ndarray]]) -> dict:
    """The arrays ``keys`` from the ``.npz`` at ``path`` (read with ``allow_pickle=False``), or ``compute()``
    written there atomically when the file is missing or unreadable (concurrent workers never read half
    a file)."""
    if path.exists():
        try:
            with np.load(path, allow_pickle=False) as z:
                return {k: z[k] for k in keys}
        except (OSError, ValueError, KeyError):
            pass  # a corrupt cache entry is recomputed and overwritten
    arrays = compute()
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile(dir=path.parent, suffix=".npz", delete=False) as tmp:
        np.savez(tmp, **arrays)
    os.replace(tmp.name, path)
    return arrays


_MEMORY: dict[str, StaticMap] = {}
MAP_KEYS = ("origin", "cell", "occupied", "clusters")


def static_map(spec: RoomSpec, config: EnvConfig, model: mujoco.MjModel) -> StaticMap:
    key = cache_key(
        {
            "digest": spec.digest,
            "cell": config.occupancy_cell,
            "k": config.num_obstacle_clusters,
            "height": config.obstacle_height,
            "version": 3,
        }
    )
    if key not in _MEMORY:

        def compute() -> dict[str, np.ndarray]:
            m = compute_static_map(spec, config, model)
            return {"origin": m.origin, "cell": np.asarray(m.cell), "occupied": m.occupied, "clusters": m.clusters}

        z = cached_arrays(cache_dir() / f"{spec.name}-{key}.npz", MAP_KEYS, compute)
        _MEMORY[key] = StaticMap(z["origin"], float(z["cell"]), z["occupied"], z["clusters"])
    return _MEMORY[key]


def occupancy_grid(spec: RoomSpec, config: EnvConfig, model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """Cells whose vertical column from the floor up to ``obstacle_height`` meets a static obstacle geom,
    tested against each geom's exact shape (box, cylinder, sphere) in its compiled world pose."""
    x0, y0, x1, y1 = spec.bounds
    cell = config.occupancy_cell
    origin = np.array([x0 - GRID_MARGIN, y0 - GRID_MARGIN])
    w = int(np.ceil((x1 - x0 + 2 * GRID_MARGIN) / cell)) + 1
    h = int(np.ceil((y1 - y0 + 2 * GRID_MARGIN) / cell)) + 1
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    xs = origin[0] + cell * np.arange(w)
    ys = origin[1] + cell * np.arange(h)
    heights = np.linspace(0.01, config.obstacle_height, 8)
    occupied = np.zeros((h, w), bool)
    obstacle_geoms = np.nonzero((model.geom_conaffinity & OBSTACLE) != 0)[0]  # robot geoms have conaffinity 0
    for g in obstacle_geoms:
        center, rot, size = data.geom_xpos[g], data.geom_xmat[g].reshape(3, 3), model.geom_size[g]
        r = model.geom_rbound[g]
        cols = np.nonzero(np.abs(xs - center[0]) <= r)[0]
        rows = np.nonzero(np.abs(ys - center[1]) <= r)[0]
        if not len(cols) or not len(rows):
            continue
        gx, gy, gz = np.meshgrid(xs[cols], ys[rows], heights, indexing="xy")  # (rows, cols, heights)
        local = (np.stack([gx, gy, gz], -1) - center) @ rot  # world -> geom frame
        kind = model.geom_type[g]
        if kind == mujoco.mjtGeom.mjGEOM_BOX:
            inside = np.all(np.abs(local) <= size, axis=-1)
        elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
            inside = (local[..., 0] ** 2 + local[..., 1] ** 2 <= size[0] ** 2) & (np.abs(local[..., 2]) <= size[1])
        elif kind == mujoco.mjtGeom.mjGEOM_SPHERE:
            inside = np.sum(local**2, axis=-1) <= size[0] ** 2
        else:
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g)
            raise ValueError(f"{spec.source}: geom {name!r} has a type the occupancy map does not handle ({kind})")
        occupied[np.ix_(rows, cols)] |= inside.any(axis=-1)
    return origin, occupied


def compute_static_map(spec: RoomSpec, config: EnvConfig, model: mujoco.MjModel) -> StaticMap:
    from sklearn.cluster import KMeans

    origin, occupied = occupancy_grid(spec, config, model)
    cell = config.occupancy_cell
    rows, cols = np.nonzero(occupied)
    points = np.stack([origin[0] + cols * cell, origin[1] + rows * cell], axis=1)
    k = config.num_obstacle_clusters
    if len(points) < k:
        raise ValueError(f"{spec.source}: only {len(points)} occupied cells, fewer than K={k} obstacle clusters")
    km = KMeans(n_clusters=k, n_init=4, random_state=0).fit(points)
    centers = km.cluster_centers_
    centers = centers[np.lexsort((centers[:, 1].round(4), centers[:, 0].round(4)))]

    return StaticMap(origin=origin, cell=cell, occupied=occupied, clusters=centers)
