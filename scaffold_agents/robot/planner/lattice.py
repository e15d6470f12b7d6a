"""The search lattice and its static obstacle map.

Nodes sit at cell centres ``arena_min + (i + 1/2) r`` in x and y (``r`` the
resolution) and on ``z_levels`` flight levels ``flight_height + (l - (L-1)/2) r``.
With a per-axis speed limit ``v_p`` every king's move (dx, dy, dz in {-1, 0, 1})
takes exactly ``dt = r / v_p`` at full speed, diagonals included, so one
uniform time step spans every move and "wait" is the move (0, 0, 0): the
time-expanded lattice is exact for the planner model, not an approximation
of it.

Static edges. Move ``d`` from node ``n`` is statically free when the robot's
box (TEB + body radius + clearance) swept along the segment stays inside the
arena and off every obstacle (exact slab test, :mod:`.geometry`). The table
depends on the half-widths only, so it is built once per TEB and cached.
It is also packed into 64-bit words along x, one word row per (level, y), for
the bit-parallel wavefront in :mod:`.search`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from scaffold_agents.robot.planner.geometry import segment_hits_static
from scaffold_agents.robot.planner.problem import PlannerConfig

WAIT = 13  # direction index of (0, 0, 0)


DIRECTIONS = np.array([[dx, dy, dz] for dz in (-1, 0, 1) for dy in (-1, 0, 1) for dx in (-1, 0, 1)], dtype=np.int64)


@dataclass(frozen=True, eq=False)
class Lattice:
    """Node geometry: ``x0 + ix r``, ``y0 + iy r``, ``levels[l]``."""

    x0: float
    y0: float
    levels: np.ndarray  # (nz,) z of each flight level
    nx: int
    ny: int
    resolution: float

    @property
    def nz(self) -> int:
        return int(self.levels.shape[0])

    @property
    def words(self) -> int:
        return (self.nx + 63) // 64

    @property
    def size(self) -> int:
        return self.nx * self.ny * self.nz

    def node_id(self, ix: int, iy: int, level: int) -> int:
        return (level * self.ny + iy) * self.nx + ix

    def position(self, node: int) -> np.ndarray:
        level, rest = divmod(int(node), self.nx * self.ny)
        iy, ix = divmod(rest, self.nx)
        return np.array([self.x0 + ix * self.resolution, self.y0 + iy * self.resolution, self.levels[level]])

    def node_at(self, p: np.ndarray, tol: float = 1e-6) -> int:
        """The node at position p, or -1."""
        fx = (p[0] - self.x0) / self.resolution
        fy = (p[1] - self.y0) / self.resolution
        ix, iy = int(round(fx)), int(round(fy))
        if abs(fx - ix) * self.resolution > tol or abs(fy - iy) * self.resolution > tol:
            return -1
        if not (0 <= ix < self.nx and 0 <= iy < self.ny):
            return -1
        matches = np.nonzero(np.abs(self.levels - p[2]) <= tol)[0]
        if matches.size == 0:
            return -1
        return self.node_id(ix, iy, int(matches[0]))

    def nodes_within(self, p: np.ndarray, reach: float, tol: float = 1e-6) -> np.ndarray:
        """Ids of every node within Chebyshev distance ``reach`` of p (sorted)."""
        r = self.resolution
        ix0 = max(0, int(np.ceil((p[0] - reach - tol - self.x0) / r)))
        ix1 = min(self.nx - 1, int(np.floor((p[0] + reach + tol - self.x0) / r)))
        iy0 = max(0, int(np.ceil((p[1] - reach - tol - self.y0) / r)))
        iy1 = min(self.ny - 1, int(np.floor((p[1] + reach + tol - self.y0) / r)))
        levels = np.nonzero(np.abs(self.levels - p[2]) <= reach + tol)[0]
        if ix1 < ix0 or iy1 < iy0 or levels.size == 0:
            return np.zeros(0, dtype=np.int64)
        ix = np.arange(ix0, ix1 + 1)
        iy = np.arange(iy0, iy1 + 1)
        ids = (levels[:, None, None] * self.ny + iy[None, :, None]) * self.nx + ix[None, None, :]
        return ids.reshape(-1).astype(np.int64)

    def positions(self, nodes: np.ndarray) -> np.ndarray:
        nodes = np.asarray(nodes, dtype=np.int64)
        level, rest = np.divmod(nodes, self.nx * self.ny)
        iy, ix = np.divmod(rest, self.nx)
        return np.stack([self.x0 + ix * self.resolution, self.y0 + iy * self.resolution, self.levels[level]], axis=-1)


def build_lattice(config: PlannerConfig) -> Lattice:
    r = config.resolution_m
    lo = np.asarray(config.arena_min, dtype=np.float64)
    hi = np.asarray(config.arena_max, dtype=np.float64)
    nx = max(1, int(np.floor((hi[0] - lo[0]) / r + 1e-9)))
    ny = max(1, int(np.floor((hi[1] - lo[1]) / r + 1e-9)))
    offsets = (np.arange(config.z_levels) - (config.z_levels - 1) / 2.0) * r
    levels = config.flight_height_m + offsets
    return Lattice(float(lo[0] + r / 2), float(lo[1] + r / 2), levels.astype(np.float64), nx, ny, r)


@njit(cache=True)
def _static_table(nx, ny, nz, x0, y0, levels, res, half_width, arena_lo, arena_hi, boxes, directions):
    ok = np.zeros((nz, ny, nx, 27), dtype=np.uint8)
    p0 = np.empty(3)
    p1 = np.empty(3)
    for l in range(nz):
        for iy in range(ny):
            for ix in range(nx):
                p0[0] = x0 + ix * res
                p0[1] = y0 + iy * res
                p0[2] = levels[l]
                if segment_hits_static(p0, p0, half_width, arena_lo, arena_hi, boxes, False):
                    continue
                for d in range(27):
                    tx = ix + directions[d, 0]
                    ty = iy + directions[d, 1]
                    tl = l + directions[d, 2]
                    if tx < 0 or tx >= nx or ty < 0 or ty >= ny or tl < 0 or tl >= nz:
                        continue
                    p1[0] = x0 + tx * res
                    p1[1] = y0 + ty * res
                    p1[2] = levels[tl]
                    if not segment_hits_static(p0, p1, half_width, arena_lo, arena_hi, boxes, False):
                        ok[l, iy, ix, d] = 1
    return ok


@njit(cache=True)
def _pack(ok, words):
    nz, ny, nx, nd = ok.shape
    bits = np.zeros((nd, nz, ny, words), dtype=np.uint64)
    one = np.uint64(1)
    for d in range(nd):
        for l in range(nz):
            for iy in range(ny):
                for ix in range(nx):
                    if ok[l, iy, ix, d]:
                        w = ix // 64
                        bits[d, l, iy, w] |= one << np.uint64(ix % 64)
    return bits


@dataclass(frozen=True, eq=False)
class StaticMap:
    """Which lattice moves are statically free, for one own half-width (TEB + radius + clearance)."""

    lattice: Lattice
    half_width: np.ndarray  # (3,)
    ok: np.ndarray  # (nz, ny, nx, 27) uint8
    bits: np.ndarray  # (27, nz, ny, words) uint64


def build_static_map(lattice: Lattice, config: PlannerConfig, half_width: np.ndarray) -> StaticMap:
    half_width = np.asarray(half_width, dtype=np.float64).reshape(3)
    ok = _static_table(
        lattice.nx,
        lattice.ny,
        lattice.nz,
        lattice.x0,
        lattice.y0,
        lattice.levels,
        lattice.resolution,
        half_width,
        np.asarray(config.arena_min, dtype=np.float64),
        np.asarray(config.arena_max, dtype=np.float64),
        config.obstacle_array,
        DIRECTIONS,
    )
    return StaticMap(lattice, half_width, ok, _pack(ok, lattice.words))
