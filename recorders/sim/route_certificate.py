"""Reusing a shortest-path answer from nearby starts while it provably holds (the path hint's per-step query).

The pursuit point is recomputed every env step, but the robot moves about 2 cm a step and the answer's shape (its
first node v, or the straight leg to the goal region) changes only every few dozen. A ``RouteCertificate`` is built
from one full query (``VisibilityGraph.route``) at an anchor ``a`` and answers later queries from starts ``s`` within
``MAX_RADIUS`` of ``a``, the robot's consecutive positions: each answer is the one the full query would give, bit
for bit (the same float operations on the same numbers), or ``None``, and the caller runs the full query (which
gives the next certificate). Why the checks suffice (delta = |s - a|, keys |s - u| + D(u) are 1-Lipschitz in s):

* Free space: ``s`` is in the certificate's component (``FreeSpace.component``, the full query's own test), and
  the step from the last answered start ``p`` to ``s`` lies in one ball clear of the boundary.
* v stays visible from ``s``: [p, v) is free (by induction from a -> v, the full query's answer), p -> s is free,
  both ring neighbours of v keep their strict side of the lines p -> v and s -> v (so v's edges stay outside the
  triangle's corner at v), and no other boundary vertex lies in the closed triangle (p, s, v); then no edge can meet
  [s, v) (it would have to leave the triangle through p -> v or p -> s). Only vertices within delta of a -> v can lie
  in it: they are found once, nearest first. The same side tests give v's tangency.
* No node comes before v: only nodes with key(a, u) < key(a, v) + 2 ``MAX_RADIUS`` can (the competitors). Each
  has a safe radius, below which it provably cannot: half its key's lead, the distance from ``a`` to the lines whose
  crossing would make it tangent, or to the lines whose crossing would end the transversal crossing of the plain
  edge that blocked it in the full query (``FreeSegments._blocker``). Beyond it the full query's own tests decide
  (key, tangency, ``FreeSegments._crossed_again``). The straight leg must be longer: its lower bound |s - goal| - r,
  or else the full query's own ``_direct_leg``.
* The straight leg (the answer at ``a``): ``_direct_leg`` itself (its free-leg capsule makes it cheap), no longer
  than the competitors' bound allows, and the competitors as above.

Equality with the full query on recorded and random starts: ``tests/test_sim_pursuit.py``.
"""

from __future__ import annotations

import bisect
import math

import numpy as np

from .geodesic import Route, VisibilityGraph

MAX_RADIUS = 0.5  # m: a certificate covers starts at most this far from its anchor (about 20 env steps of driving)
MARGIN = 1e-9  # m: comparisons the float error of the tests (~1e-15 m in a 10 m room) cannot flip
SIDE_EPS = 1e-12  # the full query's tangency tolerance (``VisibilityGraph._scan``)
ANGLE_MARGIN = 1e-9  # rad: beyond atan2's error for vertices farther than 1e-6 m from v (plain nodes have none nearer)
SIDE_FLOOR = 2e-6  # m x m: each tangency factor stays this far from 0 within a safe radius (product > 1e-12)


class RouteCertificate:
    """One full query's answer at an anchor, reusable from the starts near it (module docstring). Built by
    ``certify``; ``answer(x, y, goal, radius)`` returns ``(points, length)`` as ``VisibilityGraph.route`` would
    (points as a list of [x, y]), or ``None``. It remembers the last start it answered (the next step's origin)."""

    def __init__(self, graph: VisibilityGraph, route: Route, anchor: tuple[float, float]):
        self.graph, self.field, self.component = graph, route.field, route.component
        self.space = graph._free_space()
        self.segments = self.space.segments
        self.anchor, self.via, self.length = anchor, route.via, route.length
        self._last = anchor  # the last start answered: the origin of the next step's motion
        self._competitors = self._find_competitors()
        if self.via >= 0:
            self._init_via()

    # ---------------------------------------------------------------- construction
    def _find_competitors(self) -> list[tuple[float, int, float, float, float, float, float, float, float]]:
        """The nodes that could come before the answer within ``MAX_RADIUS``, with their safe radii, as tuples
        ``(safe, node, x, y, prev - x, prev - y, next - x, next - y, D)`` sorted by ``safe``."""
        nodes = self.field.reachable[self.component]
        ax, ay = self.anchor
        keys = nodes.keys(np.array(self.anchor))
        near = np.flatnonzero((keys < self.length + 2.0 * MAX_RADIUS + MARGIN) & (nodes.index != self.via))
        if not len(near):
            return []
        c = nodes.subset(near)
        keys = keys[near]
        safe = (keys - self.length - MARGIN) / 2.0  # half the key's lead over the answer
        dx, dy = c.x - ax, c.y - ay  # node - a
        cross_prev, cross_next = dx * c.to_prev_y - dy * c.to_prev_x, dx * c.to_next_y - dy * c.to_next_x
        len_prev, len_next = np.hypot(c.to_prev_x, c.to_prev_y), np.hypot(c.to_next_x, c.to_next_y)
        # not tangent at a: each factor keeps its sign (and |factor| >= SIDE_FLOOR) while a stays off its line
        off_line = np.minimum(
            (np.abs(cross_prev) - SIDE_FLOOR) / np.maximum(len_prev, 1e-300),
            (np.abs(cross_next) - SIDE_FLOOR) / np.maximum(len_next, 1e-300),
        )
        safe = np.where(cross_prev * cross_next < -SIDE_EPS, np.maximum(safe, off_line), safe)
        safe = np.maximum(safe, self._blocked_radius(c.index, c.x, c.y))
        rows = [
            (s, int(i), *cols)
            for s, i, *cols in zip(
                safe.tolist(),
                c.index.tolist(),
                c.x.tolist(),
                c.y.tolist(),
                c.to_prev_x.tolist(),
                c.to_prev_y.tolist(),
                c.to_next_x.tolist(),
                c.to_next_y.tolist(),
                c.dist.tolist(),
                strict=True,
            )
            if s < MAX_RADIUS
        ]
        return sorted(rows)

    def _blocked_radius(self, index: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """For each node, how far ``a`` can move while a -> node still crosses the plain edge remembered as its
        blocker transversally (0 where none is remembered or the crossing is not proper at ``a``)."""
        segments = self.segments
        edges = np.array([segments._blocker.get(i, -1) for i in index.tolist()], dtype=int)
        radius = np.zeros(len(index))
        known = np.flatnonzero(edges >= 0)
        if not len(known):
            return radius
        edge = edges[known]
        plain = segments._plain_mask[edge]
        known, edge = known[plain], edge[plain]
        ax, ay = self.anchor
        px, py = segments._a[edge, 0], segments._a[edge, 1]
        qx, qy = px + segments._d[edge, 0], py + segments._d[edge, 1]
        ux, uy = x[known], y[known]

        def line_distance(x0, y0, x1, y1):  # signed distance of a from the line (x0, y0) -> (x1, y1)
            return ((x1 - x0) * (ay - y0) - (y1 - y0) * (ax - x0)) / np.maximum(np.hypot(x1 - x0, y1 - y0), 1e-300)

        a_vs_edge = line_distance(px, py, qx, qy)
        u_vs_edge = (qx - px) * (uy - py) - (qy - py) * (ux - px)
        p_vs_ray = line_distance(ux, uy, px, py)  # P's side of line(a, u) flips exactly when a crosses line(u, P)
        q_vs_ray = line_distance(ux, uy, qx, qy)
        proper = (a_vs_edge * u_vs_edge < 0) & (p_vs_ray * q_vs_ray < 0)
        reach = np.minimum(np.minimum(np.abs(a_vs_edge), np.abs(p_vs_ray)), np.abs(q_vs_ray)) - MARGIN
        radius[known] = np.where(proper, reach, 0.0)
        return radius

    def _init_via(self) -> None:
        graph, v = self.graph, self.via
        (vx, vy), (px, py), (nx, ny) = graph.nodes[v].tolist(), graph.prev[v].tolist(), graph.next[v].tolist()
        self._v = (vx, vy, px - vx, py - vy, nx - vx, ny - vy, float(self.field.dist[v]))
        ax, ay = self.anchor
        ex, ey = vx - ax, vy - ay
        self._sides = (ex * (py - vy) - ey * (px - vx), ex * (ny - vy) - ey * (nx - vx))  # neighbours vs a -> v
        self._chain = self.field.chain(v, graph.nodes).tolist()
        # boundary vertices within MAX_RADIUS of a -> v but v and its ring neighbours (the side tests keep those out
        # of every triangle), sorted by their angle at v from the direction v -> a: a triangle (p, s, v) lies in the
        # wedge at v between v -> p and v -> s, so only the vertices between those two angles can lie in it
        verts = self.segments._a
        rel_x, rel_y = verts[:, 0] - ax, verts[:, 1] - ay
        t = np.clip((rel_x * ex + rel_y * ey) / max(ex * ex + ey * ey, 1e-300), 0.0, 1.0)
        keep = np.hypot(rel_x - t * ex, rel_y - t * ey) <= MAX_RADIUS + MARGIN
        for ox, oy in ((vx, vy), (px, py), (nx, ny)):
            keep &= ~((verts[:, 0] == ox) & (verts[:, 1] == oy))
        qx, qy = verts[keep, 0], verts[keep, 1]
        angle = np.arctan2(-ex * (qy - vy) + ey * (qx - vx), -ex * (qx - vx) - ey * (qy - vy))
        order = np.argsort(angle, kind="stable")
        self._angles = angle[order].tolist()
        self._vertices = list(zip(qx[order].tolist(), qy[order].tolist(), strict=True))

    # ---------------------------------------------------------------- queries
    def answer(self, x: float, y: float, goal: tuple[float, float], radius: float) -> tuple[list, float] | None:
        """The path (a list of [x, y]) and its length from (x, y) to the region of radius ``radius`` around
        ``goal`` (the certificate's goal field), or ``None`` when the certificate does not prove them."""
        ax, ay = self.anchor
        moved = math.hypot(x - ax, y - ay)
        if moved >= MAX_RADIUS or self.space.component((x, y)) != self.component:
            return None
        if self.via < 0:
            answer = self._direct(x, y, moved)
        else:
            answer = self._through_node(x, y, moved, goal, radius)
        if answer is not None:
            self._last = (x, y)
        return answer

    def _direct(self, x: float, y: float, moved: float) -> tuple[list, float] | None:
        leg, end = self.graph._direct_leg(np.array([x, y]), self.field, self.component)
        if not leg <= self.length + moved + MARGIN / 2:  # another piece's leg, or none: the competitors' bound fails
            return None
        if not self._no_competitor_before(x, y, moved, leg, ties_lose=True):  # a node must be shorter to win
            return None
        ex, ey = end.tolist()
        return [[x, y], [ex, ey]], leg

    def _through_node(
        self, x: float, y: float, moved: float, goal: tuple[float, float], radius: float
    ) -> tuple[list, float] | None:
        vx, vy, tpx, tpy, tnx, tny, dist = self._v
        ex, ey = vx - x, vy - y
        side_prev, side_next = ex * tpy - ey * tpx, ex * tny - ey * tnx  # as VisibilityGraph._scan computes them
        anchor_prev, anchor_next = self._sides
        if not (
            side_prev * anchor_prev > 0.0
            and side_next * anchor_next > 0.0
            and anchor_prev * anchor_next > 0.0
            and min(abs(side_prev), abs(side_next), abs(anchor_prev), abs(anchor_next)) > SIDE_EPS
        ):
            return None  # v's neighbours changed side (or nearly): tangency or the triangle argument may fail
        if not self._step_is_clear(x, y) or self._triangle_holds_a_vertex(x, y):
            return None
        key = math.sqrt(ex * ex + ey * ey) + dist  # VisibilityGraph._scan's key, the same operations
        lower = math.hypot(goal[0] - x, goal[1] - y) - radius  # no straight leg to the region is shorter
        if not lower > key + MARGIN:
            leg, _ = self.graph._direct_leg(np.array([x, y]), self.field, self.component)
            if not key < leg:
                return None
        if not self._no_competitor_before(x, y, moved, key, ties_lose=False):  # a tie might sort before v
            return None
        return [[x, y], *self._chain], key

    def _step_is_clear(self, x: float, y: float) -> bool:
        """Whether the last answered start and (x, y) lie in one ball clear of the boundary (the one
        ``FreeSpace.component`` just used for (x, y); both are tested, as envs in other threads share it), so the
        step between them is free."""
        ball = self.space._ball
        if ball is None:
            return False
        bx, by, clear2, _ = ball
        px, py = self._last
        return (px - bx) ** 2 + (py - by) ** 2 < clear2 and (x - bx) ** 2 + (y - by) ** 2 < clear2

    def _triangle_holds_a_vertex(self, x: float, y: float) -> bool:
        """Whether a boundary vertex (but v and its neighbours) may lie in the closed triangle (p, s, v), p the last
        answered start, s = (x, y): the vertices whose angle at v lies between those of p and s are tested."""
        vx, vy = self._v[:2]
        px, py = self._last
        ax, ay = self.anchor
        bx, by = ax - vx, ay - vy  # the direction the angles are measured from

        def angle(x0: float, y0: float) -> float:  # of (x0, y0) - v from v -> a
            dx, dy = x0 - vx, y0 - vy
            return math.atan2(bx * dy - by * dx, bx * dx + by * dy)

        low, high = sorted((angle(px, py), angle(x, y)))
        if high - low > 0.5 * math.pi or max(-low, high) > 0.5 * math.pi:
            return True  # a wide wedge (s far round v): not worth the proof
        lo = bisect.bisect_left(self._angles, low - ANGLE_MARGIN)
        hi = bisect.bisect_right(self._angles, high + ANGLE_MARGIN)
        turn = (x - px) * (vy - py) - (y - py) * (vx - px)  # cross(s - p, v - p): the triangle's orientation
        sign = 1.0 if turn >= 0.0 else -1.0
        for qx, qy in self._vertices[lo:hi]:
            first = sign * ((x - px) * (qy - py) - (y - py) * (qx - px))  # all three >= 0: inside (closed)
            second = sign * ((vx - x) * (qy - y) - (vy - y) * (qx - x))
            third = sign * ((px - vx) * (qy - vy) - (py - vy) * (qx - vx))
            if first >= -MARGIN and second >= -MARGIN and third >= -MARGIN:
                return True
        return False

    def _no_competitor_before(self, x: float, y: float, moved: float, value: float, ties_lose: bool) -> bool:
        """Whether no competitor can come first from (x, y): each is within its safe radius, or its key is above
        ``value`` (or equal, with ``ties_lose``), or it is not tangent, or it is blocked (the full query's own tests,
        in its own operations)."""
        segments = self.segments
        for safe, node, ux, uy, tpx, tpy, tnx, tny, dist in self._competitors:
            if safe > moved:
                return True
            dx, dy = ux - x, uy - y
            key = math.sqrt(dx * dx + dy * dy) + dist
            if key > value or (ties_lose and key == value):
                continue
            if (dx * tpy - dy * tpx) * (dx * tny - dy * tnx) < -SIDE_EPS:
                continue
            if not segments._crossed_again(x, y, ux, uy, node):
                return False
        return True


def certify(graph: VisibilityGraph, route: Route, start: np.ndarray) -> RouteCertificate | None:
    """A certificate for ``route`` (the full query from ``start``), or ``None`` where none applies: a start moved in
    from the inflated obstacles, no path, or a first node that touches another ring."""
    if route.snapped or route.component < 0 or not math.isfinite(route.length):
        return None
    if route.via >= 0 and not graph._free_space().segments._node_plain[route.via]:
        return None
    return RouteCertificate(graph, route, (float(start[0]), float(start[1])))
