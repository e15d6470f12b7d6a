"""Exact shortest walking distances around axis-aligned box obstacles.

Among polygonal obstacles the shortest path between two points is a polyline
whose inner vertices are obstacle corners (the visibility-graph theorem). With
boxes, the graph is tiny: four corners per box. Each corner is pushed
diagonally outward by a ``clearance`` so paths keep a human's body off the
furniture. For a goal ``g`` and a point ``p``

    d(p, g) = min( |p - g|                 if p sees g,
                   min_v |p - v| + D(v, g)  over corners v that p sees )

where ``D(v, g)`` is the shortest-path cost from corner ``v`` to ``g`` over the
visibility graph (Dijkstra, once per goal). ``p sees q`` when the open segment
``pq`` misses the open interior of every box, so grazing an edge is allowed.
Points inside an obstacle, or cut off from the goal, have ``d = inf``.

Everything the predictor's Q-function and the crowd simulator's route choice
need comes from this: distance fields (``distance``) and the first waypoint of
the shortest path (``next_waypoint``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numba import njit
from scipy.sparse.csgraph import dijkstra

from scaffold_agents.human_pred.grid import Box2, boxes_array


@njit(cache=True)
def segments_clear(starts: np.ndarray, ends: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(P, Q) bool: True where the segment starts[p] -> ends[q] misses every open box.

    Slab test (Liang-Barsky): the segment s + t (e - s), t in [0, 1], enters the
    open box iff the intersection of the per-axis parameter intervals where it is
    strictly between the box's faces has positive length.
    """
    n_p = starts.shape[0]
    n_q = ends.shape[0]
    n_b = boxes.shape[0]
    clear = np.ones((n_p, n_q), dtype=np.bool_)
    for p in range(n_p):
        sx = starts[p, 0]
        sy = starts[p, 1]
        for q in range(n_q):
            dx = ends[q, 0] - sx
            dy = ends[q, 1] - sy
            for b in range(n_b):
                t_lo = 0.0
                t_hi = 1.0
                hit = True
                for axis in range(2):
                    s = sx if axis == 0 else sy
                    d = dx if axis == 0 else dy
                    lo = boxes[b, 0, axis]
                    hi = boxes[b, 1, axis]
                    if abs(d) < 1e-15:
                        if not (lo < s < hi):
                            hit = False
                            break
                    else:
                        t1 = (lo - s) / d
                        t2 = (hi - s) / d
                        if t1 > t2:
                            t1, t2 = t2, t1
                        if t1 > t_lo:
                            t_lo = t1
                        if t2 < t_hi:
                            t_hi = t2
                        if t_hi - t_lo <= 1e-12:
                            hit = False
                            break
                if hit:
                    clear[p, q] = False
                    break
    return clear


@dataclass(frozen=True)
class GoalRoutes:
    """Shortest-path costs from every graph corner to one goal."""

    goal: np.ndarray  # (2,)
    corner_cost: np.ndarray  # (V,) D(v, goal), inf where unreachable


class VisibilityGraph:
    """The visibility graph of the arena's box obstacles (corners offset by ``clearance``)."""

    def __init__(
        self,
        arena_min: tuple[float, float],
        arena_max: tuple[float, float],
        obstacles: Sequence[Box2],
        clearance: float = 0.3,
    ) -> None:
        if not (np.isfinite(clearance) and clearance >= 0):
            raise ValueError(f"clearance {clearance} must be >= 0")
        self.arena_min = np.asarray(arena_min, dtype=np.float64)[:2]
        self.arena_max = np.asarray(arena_max, dtype=np.float64)[:2]
        self.boxes = boxes_array(obstacles)
        self.clearance = float(clearance)
        corners = []
        for (x0, y0), (x1, y1) in self.boxes:
            c = self.clearance
            corners += [(x0 - c, y0 - c), (x1 + c, y0 - c), (x0 - c, y1 + c), (x1 + c, y1 + c)]
        corners_arr = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
        keep = self._inside_arena(corners_arr) & ~self._inside_any_box(corners_arr)
        self.corners = np.ascontiguousarray(corners_arr[keep])
        n = len(self.corners)
        clear = segments_clear(self.corners, self.corners, self.boxes) if n else np.zeros((0, 0), bool)
        lengths = np.linalg.norm(self.corners[:, None, :] - self.corners[None, :, :], axis=-1)
        self._corner_edges = np.where(clear & ~np.eye(n, dtype=bool), lengths, np.inf)

    def _inside_arena(self, points: np.ndarray) -> np.ndarray:
        return np.all((points >= self.arena_min - 1e-9) & (points <= self.arena_max + 1e-9), axis=-1)

    def _inside_any_box(self, points: np.ndarray) -> np.ndarray:
        inside = np.zeros(len(points), dtype=bool)
        for lo, hi in self.boxes:
            inside |= np.all((points > lo) & (points < hi), axis=-1)
        return inside

    def routes_to(self, goal: tuple[float, float]) -> GoalRoutes:
        """Dijkstra from ``goal`` over the corners (the graph is undirected)."""
        goal_arr = np.asarray(goal, dtype=np.float64)[:2]
        n = len(self.corners)
        if n == 0:
            return GoalRoutes(goal_arr, np.zeros(0))
        sees_goal = segments_clear(self.corners, np.ascontiguousarray(goal_arr[None, :]), self.boxes)[:, 0]
        to_goal = np.where(sees_goal, np.linalg.norm(self.corners - goal_arr, axis=-1), np.inf)
        graph = np.full((n + 1, n + 1), np.inf)
        graph[:n, :n] = self._corner_edges
        graph[:n, n] = to_goal
        graph[n, :n] = to_goal
        # Coincident points would be a zero-weight edge, which csgraph reads as "no edge".
        graph[graph == 0.0] = 1e-12
        cost = dijkstra(graph, directed=False, indices=n)
        return GoalRoutes(goal_arr, cost[:n])

    def _costs(self, points: np.ndarray, routes: GoalRoutes, skip_reached: bool = False) -> np.ndarray:
        """(P, V + 1) cost of going to the goal via each corner (last column: straight).

        With ``skip_reached``, a corner the point already stands on is not a way
        point (it would tie with the real next hop and stall a walker).
        """
        points = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 2))
        targets = np.ascontiguousarray(np.vstack([self.corners, routes.goal[None, :]]))
        sees = segments_clear(points, targets, self.boxes)
        legs = np.linalg.norm(points[:, None, :] - targets[None, :, :], axis=-1)
        if skip_reached:
            sees[:, :-1] &= legs[:, :-1] > 1e-6
        onward = np.append(routes.corner_cost, 0.0)
        return np.where(sees, legs + onward[None, :], np.inf)

    def distance(self, points: np.ndarray, routes: GoalRoutes) -> np.ndarray:
        """Shortest walking distance (P,) from each point to the goal of ``routes``."""
        return self._costs(points, routes).min(axis=1)

    def distances(self, points: np.ndarray, goals: Sequence[tuple[float, float]] | np.ndarray) -> np.ndarray:
        """(G, P) shortest walking distances from points to each goal.

        Visibility from the points to the corners is shared by all goals, so it is
        computed once.
        """
        points = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 2))
        goals_arr = np.ascontiguousarray(np.asarray(goals, dtype=np.float64).reshape(-1, 2))
        sees_corner = segments_clear(points, self.corners, self.boxes) if len(self.corners) else None
        sees_goal = segments_clear(points, goals_arr, self.boxes)
        out = np.empty((len(goals_arr), len(points)))
        corner_legs = (
            np.linalg.norm(points[:, None, :] - self.corners[None, :, :], axis=-1) if sees_corner is not None else None
        )
        for g, goal in enumerate(goals_arr):
            best = np.where(sees_goal[:, g], np.linalg.norm(points - goal, axis=-1), np.inf)
            if sees_corner is not None:
                routes = self.routes_to(tuple(goal))
                via = np.where(sees_corner, corner_legs + routes.corner_cost[None, :], np.inf).min(axis=1)
                best = np.minimum(best, via)
            out[g] = best
        return out

    def next_waypoint(self, points: np.ndarray, routes: GoalRoutes) -> np.ndarray:
        """(P, 2) the first point of each point's shortest path to the goal.

        A point that cannot reach the goal gets the goal itself, so a simulated
        walker at least heads the right way.
        """
        costs = self._costs(points, routes, skip_reached=True)
        targets = np.vstack([self.corners, routes.goal[None, :]])
        best = np.argmin(costs, axis=1)
        unreachable = ~np.isfinite(costs[np.arange(len(costs)), best])
        best[unreachable] = len(targets) - 1
        return targets[best]

    def path(self, start: tuple[float, float], goal: tuple[float, float]) -> np.ndarray:
        """The shortest path from ``start`` to ``goal`` as waypoints (n, 2), both ends included."""
        routes = self.routes_to(goal)
        point = np.asarray(start, dtype=np.float64)[:2]
        waypoints = [point]
        for _ in range(len(self.corners) + 1):
            nxt = self.next_waypoint(point[None, :], routes)[0]
            waypoints.append(nxt)
            if np.array_equal(nxt, routes.goal):
                break
            point = nxt
        return np.asarray(waypoints)
