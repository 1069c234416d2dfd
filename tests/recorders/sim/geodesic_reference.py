"""The geodesic query as it was before the fast one (commit 8a98ed0, ``VisibilityGraph.path``): every segment
test a ``shapely.covers``, every node scanned on every call. The equality tests compare the fast
``VisibilityGraph.path`` against it."""

from __future__ import annotations

import math

import numpy as np
import shapely

from recorders.sim.geodesic import VisibilityGraph, _cross


def reference_path(
    graph: VisibilityGraph, start: np.ndarray, goal: np.ndarray, radius: float
) -> tuple[np.ndarray, float]:
    start = np.asarray(start, dtype=np.float64)
    goal = np.asarray(goal, dtype=np.float64)
    field = graph._goal_field(goal, radius)
    dist, pred, end = field.dist, field.pred, field.end
    pieces = [piece.geometry for piece in field.pieces]
    prefix = [start]
    extra = 0.0
    if not graph.is_free(start)[0]:
        boundary = shapely.shortest_line(shapely.Point(start), graph.free)
        if boundary is None or boundary.is_empty:
            return np.asarray(prefix), math.inf
        snapped = np.asarray(boundary.coords[-1])
        extra = float(np.linalg.norm(snapped - start))
        start = snapped
        prefix.append(start)
    direct, direct_end = graph._last_leg(start[None], pieces)
    best, via = float(direct[0]), -1
    if len(graph.nodes):
        reach = np.isfinite(dist)
        gaps = np.linalg.norm(graph.nodes - start, axis=1)
        d = graph.nodes - start
        tangent = _cross(d, graph.prev - graph.nodes) * _cross(d, graph.next - graph.nodes) >= -1e-12
        cand = np.nonzero(reach & (gaps + dist < best) & tangent)[0]
        order = cand[np.argsort(gaps[cand] + dist[cand])]
        for lo, hi in ((0, 8), (8, 64), (64, len(order))):
            block = order[lo:hi]
            if not len(block):
                break
            targets = graph.nodes[block]
            lines = shapely.linestrings(np.stack([np.broadcast_to(start, targets.shape), targets], axis=1))
            visible = shapely.covers(graph.free, lines)
            if visible.any():
                first = block[int(np.argmax(visible))]
                best, via = float(gaps[first] + dist[first]), int(first)
                break
    if not math.isfinite(best):
        return np.asarray(prefix), math.inf
    points = list(prefix)
    if via < 0:
        points.append(direct_end[0])
    else:
        node = via
        while node >= 0 and node < len(graph.nodes):
            points.append(graph.nodes[node])
            parent = pred[node]
            if parent == len(graph.nodes) or parent < 0:
                points.append(end[node])
                break
            node = parent
    return np.asarray(points), best + extra
