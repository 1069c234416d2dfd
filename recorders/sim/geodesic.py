"""Exact shortest paths for a disc robot: an any-angle visibility graph over the robot-inflated obstacles.

The one geodesic of the project: SPL's ``L`` (the env's ``shortest_path_length``), random-start
reachability, procedural-room validation and the warm-start planner all use it.

* Obstacles: every static obstacle geom of the *compiled* MuJoCo model (walls, targets, clutter) that
  reaches below ``obstacle_height``, as its exact footprint (box corners, cylinder and sphere discs), so
  MuJoCo stays the source of truth as in ``occupancy.py``. Shapely unions them and buffers the union
  by the inflation radius (the robot radius; the planner adds a clearance): the free space of the
  robot's centre is the room minus that buffer, and its round corners are arcs approximated by chords
  of ``ARC_SEGMENTS`` per quarter circle (sagitta < 1 mm at 0.12 m).
* Graph: the reflex corners of free space are the only places a shortest path bends. Nodes are those
  corners, edges the pairs that see each other (``shapely.covers`` of the free polygon) and are tangent
  at both ends, weighted by Euclidean length; ``scipy.sparse.csgraph.dijkstra`` does the search.
* Target: the success region, free space within ``radius`` of the goal. Each node's last leg is the
  straight segment to its nearest point of the region (per connected piece of it) when that segment is
  free. One multi-source Dijkstra per goal gives every node's distance to the region; a query from a
  start is then ``min(direct leg, |s - v| + D(v) over visible nodes v)``.
* Query cost: the path hint runs one or more queries every env step, so each answers as shapely would
  (``covers``, ``shortest_line``) from cheaper exact tests (``visibility.py``), and a query near the last one of
  its goal scans only the nodes that can still come first (``_via_node``). Equality with the former
  all-shapely query: ``tests/recorders/sim/test_sim_geodesic_reference.py``.

Built graphs are cached in memory per room fingerprint (``RoomSpec.digest``), inflation and obstacle
height; per-goal distance fields per goal and radius.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import mujoco
import numpy as np

from .mjcf import OBSTACLE
from .occupancy import cache_dir, cache_key, cached_arrays
from .room_spec import RoomSpec
from .visibility import TOL, FreeSpace, RegionPiece

ARC_SEGMENTS = 8  # chords per quarter circle (inflated corners, cylinder footprints): sagitta 0.6 mm at 0.12 m
DOMAIN_MARGIN = 0.5  # m beyond the bounds (the occupancy grid's margin), so the walls close the room
_EPS = 1e-9  # csgraph drops zero-weight edges; sources in the region start at this cost
COHERENCE_MARGIN = 0.1  # m: a full node scan keeps the nodes whose key is within this of the answer's
SCAN_WINDOW = 1.0  # m: a full scan looks first at the nodes whose key is within this of the least


def obstacle_footprints(model: mujoco.MjModel, obstacle_height: float, source: str = "model") -> list:
    """Shapely footprints (world xy) of the static obstacle geoms whose volume reaches below
    ``obstacle_height`` (the occupancy map's rule)."""
    import shapely

    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    shapes = []
    for g in np.nonzero((model.geom_conaffinity & OBSTACLE) != 0)[0]:
        center, rot, size = data.geom_xpos[g], data.geom_xmat[g].reshape(3, 3), model.geom_size[g]
        kind = model.geom_type[g]
        if kind == mujoco.mjtGeom.mjGEOM_BOX:
            signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
            corners = center + (signs * size) @ rot.T
            if corners[:, 2].min() > obstacle_height:
                continue
            shapes.append(shapely.MultiPoint(corners[:, :2]).convex_hull)
        elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
            axis = rot[:, 2]
            ends = np.stack([center + axis * size[1], center - axis * size[1]])
            if ends[:, 2].min() - size[0] * math.hypot(axis[0], axis[1]) > obstacle_height:
                continue
            discs = [shapely.Point(e[:2]).buffer(size[0], quad_segs=ARC_SEGMENTS) for e in ends]
            shapes.append(shapely.union_all(discs).convex_hull)
        elif kind == mujoco.mjtGeom.mjGEOM_SPHERE:
            below = max(0.0, center[2] - obstacle_height)  # the highest slice that counts is at obstacle_height
            if below >= size[0]:
                continue
            shapes.append(shapely.Point(center[:2]).buffer(math.sqrt(size[0] ** 2 - below**2), quad_segs=ARC_SEGMENTS))
        else:
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g)
            raise ValueError(f"{source}: geom {name!r} has a type the geodesic does not handle ({kind})")
    return shapes


@dataclass
class VisibilityGraph:
    """Free space of the robot's centre and its reflex-corner visibility graph."""

    free: object  # shapely (Multi)Polygon, prepared: where the robot's centre may be
    obstacles: object  # shapely geometry: the union of the un-inflated footprints
    nodes: np.ndarray  # (N, 2) reflex corners of free space
    prev: np.ndarray  # (N, 2) each node's neighbour before it on its ring
    next: np.ndarray  # (N, 2) and after it
    graph: object  # scipy.sparse csr (N, N), symmetric Euclidean edge lengths
    _fields: dict = field(default_factory=dict, repr=False)  # GoalField per (goal, radius)
    _last_field: tuple | None = field(default=None, repr=False)  # the last one asked for, by exact key
    _space: FreeSpace | None = field(default=None, repr=False)

    # ---------------------------------------------------------------- construction
    @classmethod
    def build(cls, obstacles: list, bounds: tuple[float, float, float, float], inflation: float) -> VisibilityGraph:
        import shapely
        from shapely.geometry.polygon import orient

        x0, y0, x1, y1 = bounds
        domain = shapely.box(x0 - DOMAIN_MARGIN, y0 - DOMAIN_MARGIN, x1 + DOMAIN_MARGIN, y1 + DOMAIN_MARGIN)
        union = shapely.union_all(obstacles) if obstacles else shapely.GeometryCollection()
        free = domain.difference(union.buffer(inflation, quad_segs=ARC_SEGMENTS)) if obstacles else domain
        free = shapely.make_valid(free)
        polygons = [g for g in getattr(free, "geoms", [free]) if isinstance(g, shapely.Polygon) and not g.is_empty]
        free = shapely.MultiPolygon(polygons) if len(polygons) != 1 else polygons[0]
        nodes, prev, nxt = [], [], []
        for poly in polygons:
            poly = orient(poly, 1.0)  # exterior CCW, holes CW: free space on the left of every ring
            for ring in (poly.exterior, *poly.interiors):
                pts = np.asarray(ring.coords)[:-1]
                a, b = np.roll(pts, 1, axis=0), np.roll(pts, -1, axis=0)
                turn = _cross(pts - a, b - pts)
                reflex = turn < -1e-12  # a right turn with free space on the left: an obstacle corner
                nodes.append(pts[reflex])
                prev.append(a[reflex])
                nxt.append(b[reflex])
        nodes_arr = np.concatenate(nodes) if nodes else np.zeros((0, 2))
        prev_arr = np.concatenate(prev) if prev else np.zeros((0, 2))
        next_arr = np.concatenate(nxt) if nxt else np.zeros((0, 2))
        shapely.prepare(free)
        graph = _edges(free, nodes_arr, prev_arr, next_arr)
        return cls(free=free, obstacles=union, nodes=nodes_arr, prev=prev_arr, next=next_arr, graph=graph)

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Plain arrays for an ``.npz`` cache (geometries as WKB bytes, no pickle)."""
        import shapely

        coo = self.graph.tocoo()
        return {
            "free_wkb": np.frombuffer(shapely.to_wkb(self.free), np.uint8),
            "obstacles_wkb": np.frombuffer(shapely.to_wkb(self.obstacles), np.uint8),
            "nodes": self.nodes,
            "prev": self.prev,
            "next": self.next,
            "edge_row": coo.row,
            "edge_col": coo.col,
            "edge_length": coo.data,
        }

    @classmethod
    def from_arrays(cls, z) -> VisibilityGraph:
        import shapely
        from scipy.sparse import coo_matrix

        free = shapely.from_wkb(z["free_wkb"].tobytes())
        shapely.prepare(free)
        n = len(z["nodes"])
        graph = coo_matrix((z["edge_length"], (z["edge_row"], z["edge_col"])), shape=(n, n)).tocsr()
        return cls(
            free=free,
            obstacles=shapely.from_wkb(z["obstacles_wkb"].tobytes()),
            nodes=z["nodes"],
            prev=z["prev"],
            next=z["next"],
            graph=graph,
        )

    # ---------------------------------------------------------------- queries
    def is_free(self, points: np.ndarray) -> np.ndarray:
        import shapely

        points = np.atleast_2d(np.asarray(points, dtype=np.float64))
        return shapely.covers(self.free, shapely.points(points))

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Distance from each point to the nearest un-inflated obstacle footprint, metres."""
        import shapely

        return shapely.distance(self.obstacles, shapely.points(np.atleast_2d(np.asarray(points, np.float64))))

    def _free_space(self) -> FreeSpace:
        """Components and segment tests of free space (``visibility.py``), built on first use."""
        if self._space is None:
            self._space = FreeSpace(self.free, self.nodes, self.prev, self.next)
        return self._space

    def _goal_field(self, goal: np.ndarray, radius: float) -> GoalField:
        """The goal's side of every query (``GoalField``), computed once per goal and radius."""
        exact = (float(goal[0]), float(goal[1]), float(radius))
        if self._last_field is not None and self._last_field[0] == exact:
            return self._last_field[1]
        key = (round(exact[0], 6), round(exact[1], 6), round(exact[2], 6))
        if key in self._fields:
            self._last_field = (exact, self._fields[key])
            return self._fields[key]
        import shapely  # below the cache look-ups: every path query starts here
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import dijkstra

        disc = shapely.Point(goal).buffer(radius, quad_segs=64)
        region = self.free.intersection(disc)
        pieces = [g for g in getattr(region, "geoms", [region]) if not g.is_empty]
        shapely.prepare(region)
        n = len(self.nodes)
        leg, end = self._last_leg(self.nodes, pieces, tangent=True)
        # A super source (index n) joined to every node by its last leg; Dijkstra from it.
        finite = np.nonzero(np.isfinite(leg))[0]
        coo = self.graph.tocoo()
        full = coo_matrix(
            (
                np.concatenate([coo.data, np.maximum(leg[finite], _EPS)]),
                (np.concatenate([coo.row, np.full(len(finite), n)]), np.concatenate([coo.col, finite])),
            ),
            shape=(n + 1, n + 1),
        ).tocsr()
        dist, pred = dijkstra(full, directed=False, indices=n, return_predecessors=True)
        dist = np.where(dist[:n] <= _EPS * 2, 0.0, dist[:n])
        space = self._free_space()
        reachable = {}
        for component in range(space.groups):
            ids = np.nonzero(np.isfinite(dist) & (space.node_component == component))[0]
            reachable[component] = _Nodes.of(ids, self.nodes, self.prev, self.next, dist)
        self._fields[key] = GoalField(
            dist, pred[:n], [RegionPiece(p, space.piece_component(p)) for p in pieces], end, reachable
        )
        self._last_field = (exact, self._fields[key])
        return self._fields[key]

    def _last_leg(self, points: np.ndarray, pieces: list, tangent: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """For each point, the length of a free straight segment to the nearest point of some region piece;
        with ``tangent`` the points are the nodes, and a leg must leave a node tangentially."""
        import shapely

        leg = np.full(len(points), np.inf)
        end = np.full((len(points), 2), np.nan)
        if not len(points):
            return leg, end
        pts = shapely.points(points)
        for piece in pieces:
            nearest = _nearest_points(pts, piece)
            length = np.linalg.norm(nearest - points, axis=1)
            inside = length < 1e-12
            check = ~inside & (length < leg)
            if tangent:
                d = nearest - points
                check &= _cross(d, self.prev - points) * _cross(d, self.next - points) >= -1e-12
            ok = inside.copy()
            ok[check] = shapely.covers(self.free, shapely.linestrings(np.stack([points, nearest], axis=1)[check]))
            better = ok & (length < leg)
            leg[better], end[better] = length[better], nearest[better]
        return leg, end

    def distance(self, start: np.ndarray, goal: np.ndarray, radius: float) -> float:
        """Shortest free path length from ``start`` to within ``radius`` of ``goal`` (inf if unreachable).
        A start inside the inflated obstacles is first moved to its nearest free point (that step counts)."""
        return self.path(start, goal, radius)[1]

    def path(self, start: np.ndarray, goal: np.ndarray, radius: float) -> tuple[np.ndarray, float]:
        """The shortest path as an (M, 2) polyline from ``start`` to the region, and its length.

        A start inside the inflated obstacles is first moved to its nearest free point. Then the path is the
        straight leg to the nearest point of a region piece if that is free (``_direct_leg``), else through the
        visible node v with the least |start - v| + D(v) (``_via_node``)."""
        start = np.asarray(start, dtype=np.float64)
        goal = np.asarray(goal, dtype=np.float64)
        field = self._goal_field(goal, radius)
        space = self._free_space()
        prefix = [start]
        extra = 0.0
        component = space.component(start)
        if component < 0:  # inside the inflated obstacles: first to the nearest free point
            import shapely

            boundary = shapely.shortest_line(shapely.points(start), self.free)
            if boundary is None or shapely.is_empty(boundary):
                return np.asarray(prefix), math.inf
            snapped = shapely.get_coordinates(boundary)[-1]
            extra = float(np.linalg.norm(snapped - start))
            start = snapped
            prefix.append(start)
            component = space.component(start)  # -1: rounding left it just outside, and nothing is reached
        best, direct_end = self._direct_leg(start, field, component)
        via = -1
        if len(self.nodes) and component >= 0:
            best, via = self._via_node(start, field, component, best)
        if not math.isfinite(best):
            return np.asarray(prefix), math.inf
        if via < 0:
            return np.array([*prefix, direct_end]), best + extra
        chain = field.chain(via, self.nodes)
        points = np.empty((len(prefix) + len(chain), 2))
        points[: len(prefix)] = prefix
        points[len(prefix) :] = chain
        return points, best + extra

    def _direct_leg(self, start: np.ndarray, field: GoalField, component: int) -> tuple[float, np.ndarray | None]:
        """The shortest free straight leg to a region piece's nearest point: its length (inf if none) and end.

        A leg found free keeps its clearance c from the boundary: a leg whose ends are both within c of that
        one's lies in the capsule of radius c around it, in free space (no segment test)."""
        segments = self._free_space().segments
        leg, leg_end = math.inf, None
        x, y = float(start[0]), float(start[1])
        for i, piece in enumerate(field.pieces):
            if component >= 0 and piece.component >= 0 and piece.component != component:
                continue  # in another component of free space: no free segment reaches it, nor is start in it
            if component < 0 and not piece.may_cover(x, y):
                continue  # a start outside free space reaches only a piece it lies in
            nearest = piece.nearest(start)
            ex, ey = float(nearest[0]), float(nearest[1])
            dx, dy = ex - x, ey - y
            length = math.sqrt(dx * dx + dy * dy)
            if length >= leg:
                continue
            if length < 1e-12:
                free = True
            elif component < 0:
                free = False  # a start outside free space reaches nothing: covers needs the whole segment
            else:
                free = False
                known = field.free_leg
                if known is not None and known[0] == i:
                    _, kx, ky, kex, key_, clearance = known
                    free = max((x - kx) ** 2 + (y - ky) ** 2, (ex - kex) ** 2 + (ey - key_) ** 2) < clearance
                if not free and segments.first_free(start, nearest[None], key=-1 - i) == 0:
                    free = True
                    c = segments.clearance(start, nearest) - TOL
                    field.free_leg = (i, x, y, ex, ey, c * c) if c > 0 else None
            if free:
                leg, leg_end = length, nearest
        return leg, leg_end

    def _via_node(self, start: np.ndarray, field: GoalField, component: int, best: float) -> tuple[float, int]:
        """``min(best, |start - v| + D(v))`` over the nodes v visible from ``start`` (and tangent there) and the
        node that attains it (-1: ``best``). The answer is the first visible node in order of |start - v| + D(v).

        Coherence: a full scan at ``a`` keeps the nodes with ``key(v, a) < bound`` (the value at ``a`` plus
        ``COHERENCE_MARGIN``; after a straight leg at most the least key, so that none is kept). Keys are
        1-Lipschitz in the start, so from any later start every node that precedes the answer (key below the
        value) is among them while ``value + |start - a| <= bound``: scanning those alone gives the full scan's
        answer, and all nodes are scanned again only when that bound fails. Along the path the value falls as
        fast as the robot moves, so the bound holds for long."""
        anchor = field.anchor
        if anchor is not None and anchor.component == component:
            moved = math.dist(start, anchor.origin)
            if len(anchor.nodes.index):
                value, via = self._scan(start, anchor.nodes, best)
            else:
                value, via = best, -1
            if value + moved + 1e-9 <= anchor.bound:
                return value, via
        nodes = field.reachable[component]
        if not len(nodes.index):
            return best, -1
        keys = nodes.keys(start)
        # First the nodes within SCAN_WINDOW of the least key: the answer when it lies among them, or when no
        # node beyond them could come before the straight leg.
        limit = float(keys.min()) + SCAN_WINDOW
        window = np.nonzero(keys < limit)[0]
        scanned = nodes.subset(window)
        value, via = self._scan(start, scanned, best)
        if via < 0 and best > limit:
            scanned, limit = nodes, math.inf
            value, via = self._scan(start, nodes, best)
        else:
            keys = keys[window]
        if math.isfinite(value):
            bound = min(value + COHERENCE_MARGIN, limit)
            if via < 0:  # the straight leg: no node below the least key, none to scan until then
                bound = min(bound, float(keys.min()))
            near = np.nonzero(keys < bound)[0]
            field.anchor = _Anchor(start.copy(), component, bound, scanned.subset(near))
        return value, via

    def _scan(self, start: np.ndarray, nodes: _Nodes, best: float) -> tuple[float, int]:
        """First visible tangent node of ``nodes`` in order of key = |start - v| + D(v), among keys below
        ``best``: (its key, its index; or ``best``, -1)."""
        dx, dy = nodes.x - start[0], nodes.y - start[1]
        keys = np.sqrt(dx * dx + dy * dy)
        keys += nodes.dist
        # tangent at v: both ring neighbours on one side of start -> v
        side = (dx * nodes.to_prev_y - dy * nodes.to_prev_x) * (dx * nodes.to_next_y - dy * nodes.to_next_x)
        cand = ((keys < best) & (side >= -1e-12)).nonzero()[0]
        if not len(cand):
            return best, -1
        order = cand[keys[cand].argsort()]
        first = self._free_space().segments.first_free(start, nodes.xy[order], nodes.index[order])
        if first < 0:
            return best, -1
        return float(keys[order[first]]), int(nodes.index[order[first]])


class _Nodes(NamedTuple):
    """A subset of the graph's nodes with their ring neighbours and distances to one goal's region, as the
    columns a scan reads (the values the former ``norm`` and ``_cross`` computed, bit for bit)."""

    index: np.ndarray  # (K,) into VisibilityGraph.nodes
    xy: np.ndarray  # (K, 2)
    x: np.ndarray  # (K,)
    y: np.ndarray
    to_prev_x: np.ndarray  # (K,) prev - node
    to_prev_y: np.ndarray
    to_next_x: np.ndarray  # (K,) next - node
    to_next_y: np.ndarray
    dist: np.ndarray  # (K,) D(v), finite

    @classmethod
    def of(cls, ids: np.ndarray, nodes: np.ndarray, prev: np.ndarray, nxt: np.ndarray, dist: np.ndarray) -> _Nodes:
        xy, to_prev, to_next = nodes[ids], prev[ids] - nodes[ids], nxt[ids] - nodes[ids]
        return cls(
            ids,
            xy,
            xy[:, 0].copy(),
            xy[:, 1].copy(),
            to_prev[:, 0].copy(),
            to_prev[:, 1].copy(),
            to_next[:, 0].copy(),
            to_next[:, 1].copy(),
            dist[ids],
        )

    def subset(self, rows: np.ndarray) -> _Nodes:
        return _Nodes(*(column[rows] for column in self))

    def keys(self, start: np.ndarray) -> np.ndarray:
        """|start - v| + D(v)."""
        dx, dy = self.x - start[0], self.y - start[1]
        return np.sqrt(dx * dx + dy * dy) + self.dist


class _Anchor(NamedTuple):
    """The last full scan of a goal field: where, in which component, and the nodes that can matter near it."""

    origin: np.ndarray
    component: int
    bound: float  # value at origin + COHERENCE_MARGIN (or less)
    nodes: _Nodes  # those with key(v, origin) < bound


@dataclass
class GoalField:
    """One goal's precomputed side of every query, from one multi-source Dijkstra, and the last answers' caches
    (answers do not depend on them)."""

    dist: np.ndarray  # (N,) each node's path length to the region (inf: unreachable)
    pred: np.ndarray  # (N,) the next node toward it (N or -1: the node's last leg)
    pieces: list[RegionPiece]  # the region's connected pieces (free space within radius of the goal)
    end: np.ndarray  # (N, 2) each node's last-leg end point
    reachable: dict[int, _Nodes]  # per free-space component, its nodes with a finite dist
    anchor: _Anchor | None = None  # the last full node scan
    free_leg: tuple | None = None  # the last straight leg found free: piece, start, end, squared clearance
    _chains: dict[int, np.ndarray] = field(default_factory=dict, repr=False)

    def chain(self, node: int, nodes: np.ndarray) -> np.ndarray:
        """The path's points from ``node`` on: the node, its successors toward the region and its last leg's end
        (an (M, 2) array, built once per node)."""
        points = self._chains.get(node)
        if points is None:
            rows, n, at = [], len(nodes), node
            while 0 <= at < n:
                rows.append(nodes[at])
                parent = self.pred[at]
                if parent == n or parent < 0:
                    rows.append(self.end[at])
                    break
                at = parent
            points = self._chains[node] = np.asarray(rows)
        return points


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _nearest_points(points, geometry) -> np.ndarray:
    import shapely

    lines = shapely.shortest_line(points, geometry)
    coords = shapely.get_coordinates(lines).reshape(-1, 2, 2)
    return coords[:, 1]


def _edges(free, nodes: np.ndarray, prev: np.ndarray, nxt: np.ndarray):
    """Symmetric csr of bitangent, mutually visible node pairs."""
    import shapely
    from scipy.sparse import coo_matrix

    n = len(nodes)
    if n < 2:
        return coo_matrix((n, n)).tocsr()
    i, j = np.triu_indices(n, k=1)
    d = nodes[j] - nodes[i]
    # Tangent at i: prev_i and next_i on one side of the line; tangent at j likewise.
    ok = _cross(d, prev[i] - nodes[i]) * _cross(d, nxt[i] - nodes[i]) >= -1e-12
    ok &= _cross(d, prev[j] - nodes[j]) * _cross(d, nxt[j] - nodes[j]) >= -1e-12
    length = np.linalg.norm(d, axis=1)
    ok &= length > 1e-12
    i, j, length = i[ok], j[ok], length[ok]
    lines = shapely.linestrings(np.stack([nodes[i], nodes[j]], axis=1))
    visible = shapely.covers(free, lines)
    i, j, length = i[visible], j[visible], length[visible]
    graph = coo_matrix(
        (np.concatenate([length, length]), (np.concatenate([i, j]), np.concatenate([j, i]))), shape=(n, n)
    )
    return graph.tocsr()


_MEMORY: dict[str, VisibilityGraph] = {}
GRAPH_KEYS = ("free_wkb", "obstacles_wkb", "nodes", "prev", "next", "edge_row", "edge_col", "edge_length")


def visibility_graph(
    spec: RoomSpec, model: mujoco.MjModel, inflation: float, obstacle_height: float
) -> VisibilityGraph:
    """The room's graph for this inflation, cached in memory and on disk per room fingerprint (the spec's
    digest), next to the occupancy maps (``$LCLA_CACHE_DIR``)."""
    key = cache_key(
        {
            "digest": spec.digest,
            "inflation": round(inflation, 6),
            "height": round(obstacle_height, 6),
            "arc_segments": ARC_SEGMENTS,
            "version": 1,
        }
    )
    if key not in _MEMORY:

        def compute() -> dict[str, np.ndarray]:
            footprints = obstacle_footprints(model, obstacle_height, spec.source)
            return VisibilityGraph.build(footprints, spec.bounds, inflation).to_arrays()

        z = cached_arrays(cache_dir() / f"{spec.name}-geodesic-{key}.npz", GRAPH_KEYS, compute)
        _MEMORY[key] = VisibilityGraph.from_arrays(z)
    return _MEMORY[key]
