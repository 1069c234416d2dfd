"""Fast exact queries on free space for the geodesic (``geodesic.VisibilityGraph.path``), which the path hint
runs every env step: each gives shapely's answer, from cheaper tests where they decide and from shapely where not.

``FreeSpace``: which connected component covers a point (``shapely.covers``; the ball of the last point's
clearance from the boundary answers for points inside it). ``RegionPiece``: the nearest point of a piece of the success
region (``shapely.shortest_line``), the foot on the chord found last while that chord provably holds it.
``FreeSegments``: whether a segment lies in free space (``shapely.covers(free, segment)``, which costs
milliseconds for a segment that crosses the ~1,000-vertex boundary), from these tests:

* no contact with the boundary (GEOS's exact ``intersects`` with the prepared boundary), from an origin in
  free space: inside, ``True``. A segment to a node (a reflex corner) always touches the boundary at the
  node, so the test runs on the segment stopped ``NODE_GAP`` short of it; the last piece is free when no other
  edge comes within twice that of the node and both ring neighbours lie strictly on one side of the segment
  (it arrives from the free side of the corner);
* a transversal crossing of a plain edge (every end point farther than ``TOL`` from the other segment's line;
  plain: no other ring touches the edge, positive length): the segment leaves free space, ``False``. The edge
  found is remembered per target and tried first next time (the robot moves little between steps), before
  any shapely call;
* anything else (a graze, an origin on the boundary, rings that touch): ``shapely.covers``.

The float error of these tests (~1e-15 m in a 10 m room) is far below ``TOL`` and ``NODE_GAP``.
"""

from __future__ import annotations

import math

import numpy as np

TOL = 1e-9  # m: a point this far from a line is on a definite side of it
NODE_GAP = 1e-7  # m: a segment to a node is tested for contact up to this short of the node
HALF_PLANE_MARGIN = 1e-9  # rad: how far past a right angle from the start's direction a piece's vertex must lie
BLOCK_ENDS = (1, 8, 64, math.inf)  # targets tested together: the first alone (usually the answer), then blocks


class FreeSegments:
    """Segment tests against the boundary of ``free`` (a prepared shapely (Multi)Polygon) with ``nodes`` the
    graph's reflex corners (vertices of its rings)."""

    def __init__(self, free, nodes: np.ndarray, prev: np.ndarray, nxt: np.ndarray):
        import shapely

        self.free = free
        starts, ends, into = [], [], []
        for poly in getattr(free, "geoms", [free]):
            for ring in (poly.exterior, *poly.interiors):
                pts = np.asarray(ring.coords)[:-1]
                first = sum(len(s) for s in starts)
                starts.append(pts)
                ends.append(np.roll(pts, -1, axis=0))
                into.append(first + np.roll(np.arange(len(pts)), 1))  # vertex k ends edge into[k], starts edge k
        a = np.concatenate(starts) if starts else np.zeros((0, 2))
        b = np.concatenate(ends) if ends else np.zeros((0, 2))
        edge_in = np.concatenate(into) if into else np.zeros(0, int)
        self._edges = np.concatenate([a, b], axis=1).tolist()  # [ax, ay, bx, by] per edge, Python floats
        self._a, self._d = a, b - a
        out_of = np.empty(len(a), int)
        out_of[edge_in] = np.arange(len(a))  # vertex k's in-edge is edge_in[k]: edge_in[k] + 1 along the ring is k
        self._prev_edge, self._next_edge = edge_in.tolist(), out_of.tolist()
        self._tree = shapely.STRtree(shapely.linestrings(np.stack([a, b], axis=1)))
        self.boundary = shapely.boundary(free)
        shapely.prepare(self.boundary)
        # Plain edges: of positive length, each vertex within TOL of its own two edges only (elsewhere rings
        # touch, or nearly: slits of 1e-17 m occur, and crossing an edge need not lead out of free space).
        plain = np.linalg.norm(b - a, axis=1) > TOL
        vertex, edge = self._tree.query(shapely.points(a), predicate="dwithin", distance=TOL)
        odd = (edge != vertex) & (edge != edge_in[vertex])
        plain[edge[odd]] = plain[vertex[odd]] = plain[edge_in[vertex[odd]]] = False
        self._plain, self._plain_mask = plain.tolist(), plain
        # Plain nodes: one vertex at the node's location, plain edges, no other edge within 2 NODE_GAP.
        index: dict[tuple[float, float], int] = {}
        for k, p in enumerate(map(tuple, a.tolist())):
            index[p] = -1 if p in index else k
        own = np.full((len(nodes), 2), -1)
        for n, p in enumerate(map(tuple, np.asarray(nodes).tolist())):
            k = index.get(p, -1)
            if k >= 0 and plain[k] and plain[edge_in[k]]:
                own[n] = (edge_in[k], k)
        if len(nodes):
            node, edge = self._tree.query(shapely.points(nodes), predicate="dwithin", distance=2 * NODE_GAP)
            crowded = (edge != own[node, 0]) & (edge != own[node, 1])
            own[node[crowded]] = -1
        self._node_plain = (own[:, 0] >= 0).tolist()
        self._nodes, self._prev, self._next = (np.asarray(x).tolist() for x in (nodes, prev, nxt))
        self._blocker: dict[int, int] = {}  # target (a node index, or a negative key) -> the last edge it crossed

    def first_free(
        self, origin: np.ndarray, targets: np.ndarray, nodes: np.ndarray | None = None, key: int = -1
    ) -> int:
        """The first ``k`` in order with segment ``origin -> targets[k]`` in free space (``shapely.covers``), -1
        if none. ``origin`` must be covered by free space. With ``nodes`` (their indices into the graph's
        nodes) the targets are those nodes; other targets remember their blocking edge under ``key`` (< 0)."""
        ox, oy = float(origin[0]), float(origin[1])
        points = targets.tolist()
        ids = [key] * len(points) if nodes is None else nodes.tolist()
        lo = 0
        for hi in BLOCK_ENDS:
            block = range(lo, min(hi, len(points)))
            if not block:
                break
            lo = hi
            # a target whose remembered edge (or one next to it) still blocks it needs no shapely call
            open_ = [j for j in block if not self._crossed_again(ox, oy, *points[j], ids[j])]
            if not open_:
                continue
            touches = self._touches(ox, oy, [points[j] for j in open_], nodes is not None)
            for j, touch in zip(open_, touches, strict=True):
                (tx, ty), target = points[j], ids[j]
                if not touch and (nodes is None or self._arrives_free(ox, oy, target)):
                    return j
                if touch and self._blocked(ox, oy, tx, ty, target):
                    continue
                if self._covers(ox, oy, tx, ty):
                    return j
        return -1

    def _touches(self, ox: float, oy: float, ends: list, to_nodes: bool) -> list[bool]:
        """Whether each segment ``origin -> end`` meets the boundary (``intersects``), one shapely call; a segment
        to a node stops ``NODE_GAP`` short of it."""
        import shapely

        coords = []
        for ex, ey in ends:
            if to_nodes:
                dx, dy = ex - ox, ey - oy
                shrink = NODE_GAP / max(math.sqrt(dx * dx + dy * dy), NODE_GAP)
                ex, ey = ex - dx * shrink, ey - dy * shrink
            coords.append(((ox, oy), (ex, ey)))
        return shapely.intersects(self.boundary, shapely.linestrings(coords)).tolist()

    def _covers(self, ox: float, oy: float, tx: float, ty: float) -> bool:
        import shapely

        return bool(shapely.covers(self.free, shapely.linestrings([[ox, oy], [tx, ty]])))

    def clearance(self, origin: np.ndarray, target: np.ndarray) -> float:
        """Distance from the segment to the boundary, m."""
        import shapely

        return float(shapely.distance(self.boundary, shapely.linestrings([origin, target])))

    def _arrives_free(self, ox: float, oy: float, node: int) -> bool:
        """The last ``NODE_GAP`` to a plain node is free: both its ring neighbours strictly on one side."""
        if not self._node_plain[node]:
            return False
        (vx, vy), (ax, ay), (bx, by) = self._nodes[node], self._prev[node], self._next[node]
        dx, dy = vx - ox, vy - oy
        side_a = dx * (ay - vy) - dy * (ax - vx)
        side_b = dx * (by - vy) - dy * (bx - vx)
        length = math.hypot(dx, dy)
        return (
            side_a * side_b > 0
            and abs(side_a) > TOL * length * math.hypot(ax - vx, ay - vy)
            and abs(side_b) > TOL * length * math.hypot(bx - vx, by - vy)
            and length > 2 * NODE_GAP
        )

    def _crossed_again(self, ox: float, oy: float, tx: float, ty: float, target: int) -> bool:
        """Whether the edge the target's segment crossed last, or one of the two on either side of it along its
        ring, is crossed again (a proof it is blocked, with no shapely call)."""
        last = self._blocker.get(target)
        if last is None:
            return False
        ahead = behind = last
        for _ in range(3):  # as the start moves, the crossing moves along the obstacle's ring
            for edge in (last,) if ahead == last == behind else (ahead, behind):
                if self._crosses(ox, oy, tx, ty, edge):
                    self._blocker[target] = edge
                    return True
            ahead, behind = self._next_edge[ahead], self._prev_edge[behind]
        return False

    def _blocked(self, ox: float, oy: float, tx: float, ty: float, target: int) -> bool:
        """Whether the segment crosses a plain edge (so it leaves free space), among the edges whose boxes it
        meets; the edge is remembered for ``target`` (a node index, or a negative key)."""
        import shapely

        near = self._tree.query(shapely.linestrings([[ox, oy], [tx, ty]]))
        if not len(near):
            return False
        a, e = self._a[near], self._d[near]
        d = np.array([tx - ox, ty - oy])
        o1 = d[0] * (a[:, 1] - oy) - d[1] * (a[:, 0] - ox)  # the edges' ends against the segment's line
        o2 = d[0] * (a[:, 1] + e[:, 1] - oy) - d[1] * (a[:, 0] + e[:, 0] - ox)
        o3 = e[:, 0] * (oy - a[:, 1]) - e[:, 1] * (ox - a[:, 0])  # the segment's ends against the edges' lines
        o4 = e[:, 0] * (ty - a[:, 1]) - e[:, 1] * (tx - a[:, 0])
        seg, edg = TOL * math.hypot(d[0], d[1]), TOL * np.sqrt(e[:, 0] ** 2 + e[:, 1] ** 2)
        proper = (
            (o1 * o2 < 0)
            & (o3 * o4 < 0)
            & (np.abs(o1) > seg)
            & (np.abs(o2) > seg)
            & (np.abs(o3) > edg)
            & (np.abs(o4) > edg)
            & self._plain_mask[near]
        )
        if not np.count_nonzero(proper):
            return False
        self._blocker[target] = int(near[int(np.argmax(proper))])
        return True

    def _crosses(self, px: float, py: float, qx: float, qy: float, edge: int) -> bool:
        """Segment p -> q crosses the plain ``edge`` transversally, every end point farther than ``TOL`` from the
        other segment's line."""
        if not self._plain[edge]:
            return False
        ax, ay, bx, by = self._edges[edge]
        dx, dy, ex, ey = qx - px, qy - py, bx - ax, by - ay
        o1, o2 = dx * (ay - py) - dy * (ax - px), dx * (by - py) - dy * (bx - px)  # the edge's ends vs the segment
        o3, o4 = ex * (py - ay) - ey * (px - ax), ex * (qy - ay) - ey * (qx - ax)  # the segment's ends vs the edge
        seg, edg = TOL * math.hypot(dx, dy), TOL * math.hypot(ex, ey)
        return o1 * o2 < 0 and o3 * o4 < 0 and abs(o1) > seg and abs(o2) > seg and abs(o3) > edg and abs(o4) > edg


class FreeSpace:
    """Free space's connected components (its polygons) and segment tests (``FreeSegments``)."""

    def __init__(self, free, nodes: np.ndarray, prev: np.ndarray, nxt: np.ndarray):
        import shapely

        self.polygons = np.array(list(getattr(free, "geoms", [free])), dtype=object)
        shapely.prepare(self.polygons)
        apart = all(
            shapely.distance(self.polygons[i], self.polygons[j]) > 1e-6
            for i in range(len(self.polygons))
            for j in range(i + 1, len(self.polygons))
        )
        self.groups = len(self.polygons) if apart else 1  # components told apart (1: some touch, all count as one)
        self.node_component = np.zeros(len(nodes), int)
        if self.groups > 1 and len(nodes):
            inside = shapely.covers(self.polygons[:, None], shapely.points(nodes)[None, :])
            self.node_component = np.argmax(inside, axis=0)
        self.segments = FreeSegments(free, nodes, prev, nxt)
        self._ball: tuple[float, float, float, int] | None = None  # x, y, squared clearance, component

    def component(self, point: np.ndarray) -> int:
        """The component covering ``point`` (the boundary counts, as ``shapely.covers``); -1 outside."""
        import shapely

        x, y = float(point[0]), float(point[1])
        ball = self._ball
        if ball is not None and (x - ball[0]) ** 2 + (y - ball[1]) ** 2 < ball[2]:
            return ball[3]
        geometry = shapely.points(point)
        inside = shapely.covers(self.polygons, geometry)
        if not np.count_nonzero(inside):
            return -1
        component = int(np.argmax(inside)) if self.groups > 1 else 0
        # the ball around the point clear of the boundary answers for the points inside it
        clearance = float(shapely.distance(self.segments.boundary, geometry)) - TOL
        self._ball = (x, y, clearance * clearance, component) if clearance > 0 else None
        return component

    def piece_component(self, piece) -> int:
        """The one component a region piece meets; -1 when components are not told apart or it meets several."""
        import shapely

        meets = np.nonzero(shapely.intersects(self.polygons, piece))[0]
        return int(meets[0]) if self.groups > 1 and len(meets) == 1 else -1


class RegionPiece:
    """One connected piece of a goal's success region, and its nearest point to a start outside it.

    ``nearest`` is ``shapely.shortest_line(start, piece)``'s far end. The robot moves little between steps,
    so the place on the outer ring found last (a vertex or a chord's interior) and its neighbours are tried
    first, each with a test that proves it holds the nearest point: a chord's foot when the start is strictly
    on one side of the chord's line and the whole piece on the other; a vertex when the start is strictly beyond
    both its chords and the whole piece lies in the wedge of the two, or else (a piece that is not convex) in the
    half-plane beyond the vertex as seen from the start (then every other point of the piece is farther).
    GEOS computes the same point by the same formula."""

    def __init__(self, geometry, component: int):
        self.geometry, self.component = geometry, component
        polygon = geometry.geom_type == "Polygon"
        rings = [geometry.exterior, *geometry.interiors] if polygon else []
        self._vertices = np.concatenate([np.asarray(r.coords)[:-1] for r in rings]) if rings else np.zeros((0, 2))
        self._ring = np.asarray(geometry.exterior.coords)[:-1].tolist() if polygon else []
        self._bounds = geometry.bounds
        self._behind: dict[int, int] = {}  # chord -> the side of its line holding the piece: +1 left, -1 right, 0
        self._wedge: dict[int, bool] = {}  # vertex -> the piece lies in the wedge of its two chords
        self._spokes: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}  # vertex -> every vertex - it, |.|
        self._last = -1  # the place found last: 2k is vertex k of the outer ring, 2k + 1 the chord from k to k + 1

    def may_cover(self, x: float, y: float) -> bool:
        """False when (x, y) lies outside the piece's bounding box by more than ``TOL``."""
        x0, y0, x1, y1 = self._bounds
        return x0 - TOL <= x <= x1 + TOL and y0 - TOL <= y <= y1 + TOL

    def nearest(self, start: np.ndarray) -> np.ndarray:
        import shapely

        x, y = float(start[0]), float(start[1])
        places = 2 * len(self._ring)
        if self._last >= 0:
            for step in (0, 1, -1, 2, -2):
                place = (self._last + step) % places
                point = self._chord_foot(x, y, place // 2) if place % 2 else self._vertex(x, y, place // 2)
                if point is not None:
                    self._last = place
                    return np.array(point)
        end = shapely.get_coordinates(shapely.shortest_line(shapely.points(start), self.geometry))[1]
        if self._ring:  # where on the outer ring it lies, to start from next time
            ring = np.asarray(self._ring)
            a, d = ring, np.roll(ring, -1, axis=0) - ring
            t = np.clip(np.einsum("ij,ij->i", end - a, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300), 0, 1)
            k = int(np.argmin(np.linalg.norm(a + t[:, None] * d - end, axis=1)))
            self._last = 2 * k if t[k] == 0.0 else 2 * ((k + 1) % len(ring)) if t[k] == 1.0 else 2 * k + 1
        return end

    def _chord_foot(self, x: float, y: float, k: int) -> tuple[float, float] | None:
        (ax, ay), (bx, by) = self._ring[k], self._ring[(k + 1) % len(self._ring)]
        dx, dy = bx - ax, by - ay
        length2 = dx * dx + dy * dy
        r = ((x - ax) * dx + (y - ay) * dy) / length2 if length2 > TOL * TOL else -1.0
        if not TOL < r < 1.0 - TOL:
            return None
        side = dx * (y - ay) - dy * (x - ax)
        if abs(side) <= TOL * math.sqrt(length2):
            return None
        behind = self._behind.get(k)
        if behind is None:
            across = dx * (self._vertices[:, 1] - ay) - dy * (self._vertices[:, 0] - ax)
            left, right = bool(np.all(across >= -1e-12 * length2)), bool(np.all(across <= 1e-12 * length2))
            behind = self._behind[k] = 1 if left else -1 if right else 0
        if behind == 0 or (side > 0) == (behind > 0):
            return None
        return ax + r * dx, ay + r * dy

    def _vertex(self, x: float, y: float, k: int) -> tuple[float, float] | None:
        n = len(self._ring)
        (wx, wy), (px, py), (nx, ny) = self._ring[k], self._ring[k - 1], self._ring[(k + 1) % n]
        sx, sy = x - wx, y - wy
        reach = math.hypot(sx, sy)
        if (px - wx) * sx + (py - wy) * sy >= -TOL * reach * math.hypot(px - wx, py - wy) or (nx - wx) * sx + (
            ny - wy
        ) * sy >= -TOL * reach * math.hypot(nx - wx, ny - wy):
            return None
        wedge = self._wedge.get(k)
        if wedge is None:  # every vertex in the closed wedge of the two chords at k, a convex corner
            u, v = np.array([px - wx, py - wy]), np.array([nx - wx, ny - wy])
            rel = self._vertices - (wx, wy)
            turn = u[0] * v[1] - u[1] * v[0]
            scale = 1e-12 * np.linalg.norm(rel, axis=1) * max(np.linalg.norm(u), np.linalg.norm(v))
            inside_u = np.sign(turn) * (u[0] * rel[:, 1] - u[1] * rel[:, 0]) >= -scale
            inside_v = np.sign(turn) * (rel[:, 0] * v[1] - rel[:, 1] * v[0]) >= -scale
            wedge = self._wedge[k] = bool(turn != 0 and np.all(inside_u & inside_v))
        if wedge:
            return wx, wy
        # Every vertex q in the closed half-plane (q - w).(s - w) <= 0 (by a margin, but for w itself): then the open
        # ball around s through w misses the piece, and every point of it but w is strictly farther.
        spokes = self._spokes.get(k)
        if spokes is None:
            rel = self._vertices - (wx, wy)
            spokes = self._spokes[k] = (rel[:, 0].copy(), rel[:, 1].copy(), HALF_PLANE_MARGIN * np.hypot(*rel.T))
        rel_x, rel_y, margin = spokes
        beyond = rel_x * sx
        beyond += rel_y * sy
        beyond += margin * reach
        return (wx, wy) if np.count_nonzero(beyond <= 0.0) == len(beyond) else None
