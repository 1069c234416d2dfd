"""The pursuit point on the room's exact shortest path: where the geodesic planner steers, and the expert's
optional path hint (``EnvConfig.path_hint = "pursuit"``).

One implementation serves both, so the hint in the observation is the very point the planner's label steers
toward (``recorders.expert.planner``). From the robot's position the guide finds the shortest path to a disc
0.35 m inside the success radius over the obstacles inflated by the robot radius plus a clearance, trying the
clearances ``levels`` from the largest down (a gap narrower than twice the margin closes the free space of the
larger ones) and at last the robot-radius geodesic (SPL's own); the point ``lookahead`` metres along the path is
the target. A smaller clearance gets a shorter lookahead, ``clip(2 c, min_lookahead, lookahead)``: pure pursuit
cuts a corner by up to half its lookahead, which must stay inside the margin. Within ``success_distance - 0.3``
of the goal the target is the goal itself.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .geodesic import VisibilityGraph, visibility_graph

FALLBACK_CLEARANCES: tuple[float, ...] = (0.15, 0.08, 0.03)  # m, tried below the first clearance, largest first
MIN_LOOKAHEAD = 0.15  # m, the lookahead at the robot-radius geodesic (clearance 0)
ROUTE_SLACK, ROUTE_MARGIN = 1.1, 0.3  # a level's path counts as the shortest route within 10 % + 0.3 m of it


def clearance_levels(clearance: float) -> tuple[float, ...]:
    """``clearance`` followed by the fallback clearances below it."""
    return (float(clearance), *(c for c in FALLBACK_CLEARANCES if c < clearance))


def point_along(path: np.ndarray, distance: float) -> np.ndarray:
    """The point ``distance`` metres along the polyline ``path`` (its end if it is shorter)."""
    points = np.asarray(path, dtype=np.float64).tolist()  # a few points: plain floats beat numpy here
    travelled = 0.0
    for (ax, ay), (bx, by) in zip(points[:-1], points[1:], strict=True):
        dx, dy = bx - ax, by - ay
        length = math.sqrt(dx * dx + dy * dy)
        if travelled + length >= distance:
            f = (distance - travelled) / max(length, 1e-12)
            return np.array([ax + dx * f, ay + dy * f])
        travelled += length
    return np.asarray(path[-1])


class PathGuide:
    """Pursuit targets in one compiled room. ``target(position, goal)`` returns ``(point, path_length)``: the
    world-frame point to steer toward and the length of the path it lies on (0 once the goal itself is the
    target, ``inf`` when no path exists and the goal is returned). The last query is memoised, so the env's
    hint and the planner's label at the same pose cost one search."""

    def __init__(
        self,
        spec: Any,
        model: Any,
        config: Any,
        clearance: float,
        lookahead: float,
        geodesic: VisibilityGraph | None = None,
    ):
        self.config = config
        self.clearance, self.lookahead = float(clearance), float(lookahead)
        self.levels = [
            (c, visibility_graph(spec, model, config.robot_radius + c, config.obstacle_height))
            for c in clearance_levels(clearance)
        ]
        if geodesic is None:
            geodesic = visibility_graph(spec, model, config.robot_radius, config.obstacle_height)
        self.levels.append((0.0, geodesic))
        self._last: tuple[tuple[float, ...], tuple[np.ndarray, float]] | None = None

    def matches(self, clearance: float, lookahead: float) -> bool:
        return math.isclose(self.clearance, clearance) and math.isclose(self.lookahead, lookahead)

    def target(self, position: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, float]:
        key = (float(position[0]), float(position[1]), float(goal[0]), float(goal[1]))
        if self._last is not None and self._last[0] == key:
            return self._last[1]
        cfg = self.config
        start = np.array(key[:2])
        goal = np.asarray(goal, dtype=np.float64)
        result: tuple[np.ndarray, float] = (goal, math.inf)
        if math.hypot(goal[0] - start[0], goal[1] - start[1]) <= cfg.success_distance - 0.3:
            result = (goal, 0.0)
        else:
            radius = cfg.success_distance - 0.35
            # The robot-radius path is the shortest (free space shrinks as the inflation grows); the target lies on
            # the largest clearance's path that is about as short: the shortest route, with as much margin as that
            # route allows. (The first level with any path would do in open space, but where a gap closes the
            # larger clearances' free space it sends the robot the long way round, and flips with the next level
            # as the robot moves.)
            geodesic = self.levels[-1][1]  # clearance 0, the robot-radius geodesic
            straight = max(math.hypot(goal[0] - start[0], goal[1] - start[1]) - radius, 0.0)  # no path is shorter
            base = None
            for clearance, graph in self.levels:
                path, length = base if base is not None and graph is geodesic else graph.path(start, goal, radius)
                if not math.isfinite(length) or len(path) < 2:
                    continue
                if length > straight * ROUTE_SLACK + ROUTE_MARGIN:  # maybe the long way: compare with the geodesic
                    base = base if base is not None else geodesic.path(start, goal, radius)
                    if math.isfinite(base[1]) and length > base[1] * ROUTE_SLACK + ROUTE_MARGIN:
                        continue
                ahead = min(self.lookahead, max(MIN_LOOKAHEAD, 2.0 * clearance))
                result = (point_along(path, ahead), float(length))
                break
        self._last = (key, result)
        return result
