"""The crowd's own navigation: a travel-time field per goal on an occupancy grid of the room.

Deliberately not the predictor's model (no import from ``human_pred``): the
robots' predictor plans exact shortest paths that graze corners; people keep
their distance from walls and corners and cut through the middle of a
doorway. So each goal gets the solution T of the eikonal equation

    |grad T(x)| = c(x),   T(goal) = 0,

computed by fast marching (Sethian 1996) on a grid of the room, with a cost
per metre c that grows as the clearance d(x) (distance from x to the nearest
obstacle or arena wall) shrinks:

    c = 1 + comfort_cost * max(0, 1 - (d - r) / comfort_m)^2     where d >= r,
    c = blocked_cost                                             where d < r,

r being the body radius. The walker follows -grad T, interpolated
bilinearly between cell centres; inside the inflated obstacles (only after a
shove) the field is steep but finite, so it leads out again. Unlike a
visibility graph, one field answers for every position, so there is nothing
to re-plan when someone is pushed off course.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence

import numpy as np
from numba import njit

from scaffold_agents.sim.passages import Passages

Box2 = tuple[tuple[float, float], tuple[float, float]]


@dataclass(frozen=True)
class NavParams:
    resolution_m: float = 0.1
    # Within this much clearance beyond the body, walls and corners cost extra: people keep off them.
    comfort_m: float = 0.6
    comfort_cost: float = 2.0
    # Per metre inside the inflated obstacles: finite, so a shoved body is led out, but no short cut.
    blocked_cost: float = 1000.0


def boxes_array(boxes: Sequence[Box2]) -> np.ndarray:
    """Obstacle boxes as float64 (O, 2, 2): [o, 0] min corner, [o, 1] max corner."""
    array = np.asarray(boxes, dtype=np.float64).reshape(-1, 2, 2)
    if not np.all(np.isfinite(array)) or np.any(array[:, 0] >= array[:, 1]):
        raise ValueError("obstacle boxes must be finite with min < max on x and y")
    return array


def clearance(points: np.ndarray, arena_min: np.ndarray, arena_max: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(N,) signed distance from each point to the nearest obstacle box or arena wall (negative inside)."""
    walls = np.minimum(points - arena_min, arena_max - points).min(axis=1)
    if not len(boxes):
        return walls
    lo, hi = boxes[None, :, 0], boxes[None, :, 1]
    p = points[:, None, :]
    outside = np.linalg.norm(p - np.clip(p, lo, hi), axis=2)
    depth = np.minimum(p - lo, hi - p).min(axis=2)  # > 0 only inside
    return np.minimum(walls, np.where(outside > 0, outside, -depth).min(axis=1))


@njit(cache=True)
def _eikonal_update(T, known, cost, h, iy, ix):
    ny, nx = T.shape
    a = np.inf
    if ix > 0 and known[iy, ix - 1]:
        a = T[iy, ix - 1]
    if ix + 1 < nx and known[iy, ix + 1]:
        a = min(a, T[iy, ix + 1])
    b = np.inf
    if iy > 0 and known[iy - 1, ix]:
        b = T[iy - 1, ix]
    if iy + 1 < ny and known[iy + 1, ix]:
        b = min(b, T[iy + 1, ix])
    if a > b:
        a, b = b, a
    f = cost[iy, ix] * h
    if not np.isfinite(b) or b - a >= f:
        return a + f
    return 0.5 * (a + b + math.sqrt(2.0 * f * f - (b - a) * (b - a)))


@njit(cache=True)
def _fast_march(cost, h, seed_iy, seed_ix, seed_t):
    """First-order fast marching from the seed cells; unreachable cells stay inf."""
    ny, nx = cost.shape
    T = np.full((ny, nx), np.inf)
    known = np.zeros((ny, nx), dtype=np.bool_)
    heap = [(0.0, 0, 0)]
    heap.pop()
    for k in range(len(seed_t)):
        if seed_t[k] < T[seed_iy[k], seed_ix[k]]:
            T[seed_iy[k], seed_ix[k]] = seed_t[k]
            heapq.heappush(heap, (seed_t[k], seed_iy[k], seed_ix[k]))
    dy = (0, 0, -1, 1)
    dx = (-1, 1, 0, 0)
    while len(heap):
        t, iy, ix = heapq.heappop(heap)
        if known[iy, ix] or t > T[iy, ix]:
            continue
        known[iy, ix] = True
        for k in range(4):
            jy, jx = iy + dy[k], ix + dx[k]
            if jy < 0 or jy >= ny or jx < 0 or jx >= nx or known[jy, jx]:
                continue
            candidate = _eikonal_update(T, known, cost, h, jy, jx)
            if candidate < T[jy, jx]:
                T[jy, jx] = candidate
                heapq.heappush(heap, (candidate, jy, jx))
    return T


@njit(cache=True)
def _sample(stack, origin, h, points, fields):
    """Bilinear T between the four surrounding cell centres, and -grad of that bilinear patch, normalized."""
    ny, nx = stack.shape[1], stack.shape[2]
    n = points.shape[0]
    value = np.empty(n)
    direction = np.zeros((n, 2))
    for k in range(n):
        ux = (points[k, 0] - origin[0]) / h - 0.5
        uy = (points[k, 1] - origin[1]) / h - 0.5
        ix = min(max(int(math.floor(ux)), 0), nx - 2)
        iy = min(max(int(math.floor(uy)), 0), ny - 2)
        fx = min(max(ux - ix, 0.0), 1.0)
        fy = min(max(uy - iy, 0.0), 1.0)
        f = fields[k]
        t00, t10 = stack[f, iy, ix], stack[f, iy, ix + 1]
        t01, t11 = stack[f, iy + 1, ix], stack[f, iy + 1, ix + 1]
        value[k] = (1 - fx) * (1 - fy) * t00 + fx * (1 - fy) * t10 + (1 - fx) * fy * t01 + fx * fy * t11
        if not (np.isfinite(t00) and np.isfinite(t10) and np.isfinite(t01) and np.isfinite(t11)):
            continue  # next to a part of the room the goal cannot be reached from
        gx = -((1 - fy) * (t10 - t00) + fy * (t11 - t01))
        gy = -((1 - fx) * (t01 - t00) + fx * (t11 - t10))
        norm = math.sqrt(gx * gx + gy * gy)
        if norm > 1e-12:
            direction[k, 0] = gx / norm
            direction[k, 1] = gy / norm
    return value, direction


class RoomGrid:
    """Cell centres, clearance and cost of one room for bodies of radius ``body_radius_m``; fields per goal."""

    def __init__(self, arena_min: np.ndarray, arena_max: np.ndarray, boxes: np.ndarray,
                 body_radius_m: float, params: NavParams = NavParams()) -> None:
        self.params = params
        self.origin = np.asarray(arena_min, dtype=float)
        self.h = params.resolution_m
        span = np.asarray(arena_max, dtype=float) - self.origin
        self.nx, self.ny = (max(2, int(math.ceil(s / self.h))) for s in span)
        xs = self.origin[0] + (np.arange(self.nx) + 0.5) * self.h
        ys = self.origin[1] + (np.arange(self.ny) + 0.5) * self.h
        centres = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
        self.clearance = clearance(centres, self.origin, np.asarray(arena_max, float), boxes).reshape(self.ny, self.nx)
        spare = np.clip(1.0 - (self.clearance - body_radius_m) / params.comfort_m, 0.0, 1.0)
        self.cost = np.where(self.clearance < body_radius_m, params.blocked_cost, 1.0 + params.comfort_cost * spare**2)
        self._fields: dict[tuple[float, float], int] = {}
        self.stack = np.zeros((0, self.ny, self.nx))
        self._passages: dict[tuple[float, float], Passages] = {}

    def passages(self, width_m: float, near_m: float) -> Passages:
        """The room's narrow passages (:mod:`scaffold_agents.sim.passages`), computed on first use."""
        key = (float(width_m), float(near_m))
        if key not in self._passages:
            self._passages[key] = Passages(self.clearance, self.origin, self.h, *key)
        return self._passages[key]

    def field_index(self, goal: tuple[float, float]) -> int:
        """Index into ``stack`` of the travel-time field to ``goal`` (computed on first use)."""
        key = (float(goal[0]), float(goal[1]))
        index = self._fields.get(key)
        if index is None:
            field = self._march_to(np.array(key))
            index = self._fields[key] = len(self.stack)
            self.stack = np.concatenate([self.stack, field[None]])
        return index

    def _march_to(self, goal: np.ndarray) -> np.ndarray:
        # Seed the cells around the goal with their exact (cost-weighted) distance to it.
        u = (goal - self.origin) / self.h - 0.5
        ix = np.clip(np.floor(u[0]) + np.arange(-1, 3), 0, self.nx - 1).astype(np.int64)
        iy = np.clip(np.floor(u[1]) + np.arange(-1, 3), 0, self.ny - 1).astype(np.int64)
        gy, gx = (a.ravel() for a in np.meshgrid(iy, ix, indexing="ij"))
        centres = self.origin + (np.column_stack([gx, gy]) + 0.5) * self.h
        t0 = np.linalg.norm(centres - goal, axis=1) * self.cost[gy, gx]
        return _fast_march(self.cost, self.h, gy, gx, t0)

    def _stencil(self, points: np.ndarray):
        u = (points - self.origin) / self.h - 0.5
        i0 = np.clip(np.floor(u).astype(np.int64), 0, [self.nx - 2, self.ny - 2])
        f = np.clip(u - i0, 0.0, 1.0)
        return i0[:, 0], i0[:, 1], f[:, 0], f[:, 1]

    def sample(self, points: np.ndarray, fields: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """T at each point on field ``fields[n]`` (N,), and the unit direction of -grad T (N, 2; 0 where undefined)."""
        return _sample(self.stack, self.origin, self.h, np.ascontiguousarray(points, dtype=np.float64),
                       np.ascontiguousarray(fields, dtype=np.int64))

    def clearance_at(self, points: np.ndarray) -> np.ndarray:
        """(N,) clearance interpolated bilinearly between cell centres."""
        return self._bilinear(self.clearance[None], points, np.zeros(len(points), dtype=np.int64))

    def _bilinear(self, stack: np.ndarray, points: np.ndarray, layers: np.ndarray) -> np.ndarray:
        ix, iy, fx, fy = self._stencil(points)
        return ((1 - fx) * (1 - fy) * stack[layers, iy, ix] + fx * (1 - fy) * stack[layers, iy, ix + 1]
                + (1 - fx) * fy * stack[layers, iy + 1, ix] + fx * fy * stack[layers, iy + 1, ix + 1])


@lru_cache(maxsize=16)
def _cached_room(arena: tuple, boxes: tuple, body_radius_m: float, params: NavParams) -> RoomGrid:
    return RoomGrid(np.array(arena[0]), np.array(arena[1]), boxes_array(boxes), body_radius_m, params)


def room_grid(arena_min: np.ndarray, arena_max: np.ndarray, boxes: np.ndarray, body_radius_m: float,
              params: NavParams = NavParams()) -> RoomGrid:
    """The grid of a room, shared by every crowd in the process with the same room (fields are pure
    functions of room and goal, so the fast-time harness marches each goal once, not once per episode)."""
    key_boxes = tuple(tuple(map(tuple, b)) for b in np.asarray(boxes, float).reshape(-1, 2, 2).tolist())
    arena = (tuple(map(float, arena_min)), tuple(map(float, arena_max)))
    return _cached_room(arena, key_boxes, float(body_radius_m), params)
