"""Static-scene geometry derived once per room: the 2D occupancy map, the K obstacle clusters and the
geodesic distance field used for SPL.

* Occupancy (App. "Obstacle clustering"): a grid of ``occupancy_cell`` metres over the bounds plus a
  margin (so the walls are inside it). A cell is occupied when a vertical MuJoCo ray from
  ``obstacle_height`` down to the floor hits a static obstacle geom; MuJoCo's own geometry is the
  source of truth, so rotated or compound parts need no special cases.
* Clusters: scikit-learn's ``KMeans`` (fixed seed) over the occupied cell centres, sorted by (x, y) so
  the order is stable across platforms and label permutations.
* Geodesics: the occupancy inflated by the robot radius (``scipy.ndimage``), an 8-connected grid graph
  and ``scipy.sparse.csgraph.dijkstra`` from the start cell.

Results are cached in memory and on disk (``$LCLA_CACHE_DIR`` or ``~/.cache/lcla``) keyed by the
spec's digest and the config fields that affect them, as ``.npz`` files read with
``allow_pickle=False``.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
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
    start_distance: np.ndarray  # (H, W) geodesic distance from the start (inf where unreachable)

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        h, w = self.occupied.shape
        xs = self.origin[0] + self.cell * np.arange(w)
        ys = self.origin[1] + self.cell * np.arange(h)
        return xs, ys

    def shortest_path_to_region(self, center: np.ndarray, radius: float) -> float:
        """Geodesic length from the start to the nearest free cell within ``radius`` of ``center``."""
        xs, ys = self.cell_centers()
        inside = (xs[None, :] - center[0]) ** 2 + (ys[:, None] - center[1]) ** 2 < radius**2
        values = self.start_distance[inside]
        return float(values.min()) if values.size else float("inf")


def cache_dir() -> Path:
    """Where per-room derived geometry is cached: ``$LCLA_CACHE_DIR/static_maps`` (``~/.cache/lcla``)."""
    return Path(os.environ.get("LCLA_CACHE_DIR", Path.home() / ".cache" / "lcla")) / "static_maps"


def _key(spec: RoomSpec, config: EnvConfig) -> str:
    fields = {
        "digest": spec.digest,
        "cell": config.occupancy_cell,
        "k": config.num_obstacle_clusters,
        "height": config.obstacle_height,
        "radius": config.robot_radius,
        "version": 2,
    }
    return hashlib.sha256(json.dumps(fields, sort_keys=True).encode()).hexdigest()[:24]


_MEMORY: dict[str, StaticMap] = {}


def static_map(spec: RoomSpec, config: EnvConfig, model: mujoco.MjModel) -> StaticMap:
    key = _key(spec, config)
    if key in _MEMORY:
        return _MEMORY[key]
    path = cache_dir() / f"{spec.name}-{key}.npz"
    result = None
    if path.exists():
        try:
            with np.load(path, allow_pickle=False) as z:
                result = StaticMap(z["origin"], float(z["cell"]), z["occupied"], z["clusters"], z["start_distance"])
        except (OSError, ValueError, KeyError):
            result = None  # a corrupt cache entry is recomputed and overwritten
    if result is None:
        result = compute_static_map(spec, config, model)
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path.parent, suffix=".npz", delete=False) as tmp:
            np.savez(tmp, origin=result.origin, cell=result.cell, occupied=result.occupied,
                     clusters=result.clusters, start_distance=result.start_distance)
        os.replace(tmp.name, path)  # atomic: concurrent workers never read half a file
    _MEMORY[key] = result
    return result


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
            raise ValueError(f"{spec.source}: geom {name!r} has a type "
                             f"the occupancy map does not handle ({kind})")
        occupied[np.ix_(rows, cols)] |= inside.any(axis=-1)
    return origin, occupied


def inflate(occupied: np.ndarray, radius: float, cell: float) -> np.ndarray:
    """``occupied`` dilated by a disk of ``radius`` metres (cells a robot of that radius cannot centre on)."""
    from scipy import ndimage

    r = int(np.ceil(radius / cell))
    yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
    return ndimage.binary_dilation(occupied, structure=(xx**2 + yy**2) <= r**2)


# 16-connected grid: straight, diagonal and knight moves (a knight move needs both cells it crosses
# free). Straight lines come out within 2.7% of their length instead of 8% with 8 moves.
GRID_MOVES: dict[tuple[int, int], list[tuple[int, int]]] = {
    (0, 1): [], (1, 0): [], (1, 1): [(0, 1), (1, 0)], (1, -1): [(0, -1), (1, 0)],
    (1, 2): [(0, 1), (1, 1)], (2, 1): [(1, 0), (1, 1)], (2, -1): [(1, 0), (1, -1)], (1, -2): [(0, -1), (1, -1)],
}


def grid_graph(free: np.ndarray, cell: float):
    """The undirected grid graph over the ``free`` cells (``(H, W)`` bool; node ``row * W + col``) with
    ``GRID_MOVES`` edges weighted by their length in metres, as a scipy CSR matrix for ``dijkstra``."""
    from scipy.sparse import coo_matrix

    h, w = free.shape
    index = np.arange(h * w).reshape(h, w)

    def window(dr: int, dc: int) -> tuple[slice, slice]:
        """Rows/cols of cells whose neighbour at (dr, dc) lies on the grid; offset windows below."""
        return slice(max(0, -dr), h - max(0, dr)), slice(max(0, -dc), w - max(0, dc))

    def shifted(array: np.ndarray, base: tuple[int, int], dr: int, dc: int) -> np.ndarray:
        rows, cols = window(*base)
        return array[rows.start + dr : rows.stop + dr, cols.start + dc : cols.stop + dc]

    src, dst, weight = [], [], []
    for (dr, dc), crossed in GRID_MOVES.items():
        rows, cols = window(dr, dc)
        ok = free[rows, cols] & shifted(free, (dr, dc), dr, dc)
        for cr, cc in crossed:
            ok &= shifted(free, (dr, dc), cr, cc)
        src.append(index[rows, cols][ok])
        dst.append(shifted(index, (dr, dc), dr, dc)[ok])
        weight.append(np.full(int(ok.sum()), cell * np.hypot(dr, dc)))
    return coo_matrix(
        (np.concatenate(weight), (np.concatenate(src), np.concatenate(dst))), shape=(h * w, h * w)
    ).tocsr()


def compute_static_map(spec: RoomSpec, config: EnvConfig, model: mujoco.MjModel) -> StaticMap:
    from scipy.sparse.csgraph import dijkstra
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

    # Geodesic distance field from the start over free space inflated by the robot radius.
    blocked = inflate(occupied, config.robot_radius, cell)
    graph = grid_graph(~blocked, cell)
    h, w = occupied.shape
    index = np.arange(h * w).reshape(h, w)
    start_rc = (int(round((spec.start[1] - origin[1]) / cell)), int(round((spec.start[0] - origin[0]) / cell)))
    if blocked[start_rc]:
        raise ValueError(
            f"{spec.source}: start {list(spec.start)} is inside an obstacle (inflated by the robot radius)"
        )
    dist = dijkstra(graph, directed=False, indices=index[start_rc]).reshape(h, w)
    return StaticMap(origin=origin, cell=cell, occupied=occupied, clusters=centers, start_distance=dist)
