"""The arena grid: square cells over the floor, with the cells static obstacles block.

Cell ``(i, j)`` covers ``[x0 + i h, x0 + (i + 1) h) x [y0 + j h, y0 + (j + 1) h)``
for resolution ``h`` and arena corner ``(x0, y0)``; arrays are indexed
``[i, j]`` (x first). A cell is free when its centre is outside every obstacle
box, so a human's centre is never predicted inside furniture.

Boxes are plain data: ``((x_min, y_min), (x_max, y_max))``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy import ndimage

Box2 = tuple[tuple[float, float], tuple[float, float]]


def boxes_array(boxes: Sequence[Box2]) -> np.ndarray:
    """Obstacle boxes as a float64 array of shape (O, 2, 2): [o, 0] = min corner, [o, 1] = max corner."""
    array = np.asarray(boxes, dtype=np.float64).reshape(-1, 2, 2)
    if not np.all(np.isfinite(array)):
        raise ValueError("obstacle boxes must be finite")
    if np.any(array[:, 0] >= array[:, 1]):
        raise ValueError("every obstacle box needs min < max on x and y")
    return array


@dataclass(frozen=True)
class ArenaGrid:
    """A regular grid over an axis-aligned arena, with a mask of free cells."""

    origin: tuple[float, float]
    resolution: float
    shape: tuple[int, int]
    free: np.ndarray  # (nx, ny) bool
    arena_max: tuple[float, float]
    obstacles: np.ndarray = field(repr=False)  # (O, 2, 2)
    # For each cell, the index (i, j) of the nearest free cell (itself when free).
    nearest_free: np.ndarray = field(repr=False)  # (2, nx, ny) int

    @classmethod
    def build(
        cls,
        arena_min: tuple[float, float],
        arena_max: tuple[float, float],
        obstacles: Sequence[Box2],
        resolution: float,
    ) -> "ArenaGrid":
        (x0, y0), (x1, y1) = (float(arena_min[0]), float(arena_min[1])), (float(arena_max[0]), float(arena_max[1]))
        if not (np.isfinite([x0, y0, x1, y1]).all() and x1 > x0 and y1 > y0):
            raise ValueError(f"arena {arena_min}..{arena_max} must be finite with min < max")
        if not (np.isfinite(resolution) and resolution > 0):
            raise ValueError(f"grid resolution {resolution} must be positive")
        # A cell belongs to the arena when most of it does; the last partial cell is kept
        # only if at least half of it lies inside.
        nx = max(1, int(np.floor((x1 - x0) / resolution + 0.5)))
        ny = max(1, int(np.floor((y1 - y0) / resolution + 0.5)))
        boxes = boxes_array(obstacles)
        cx = x0 + (np.arange(nx) + 0.5) * resolution
        cy = y0 + (np.arange(ny) + 0.5) * resolution
        free = np.ones((nx, ny), dtype=bool)
        for (bx0, by0), (bx1, by1) in boxes:
            inside_x = (cx >= bx0) & (cx <= bx1)
            inside_y = (cy >= by0) & (cy <= by1)
            free &= ~(inside_x[:, None] & inside_y[None, :])
        if not free.any():
            raise ValueError("obstacles cover the whole arena: no free cell")
        _, nearest = ndimage.distance_transform_edt(~free, return_indices=True)
        return cls((x0, y0), float(resolution), (nx, ny), free, (x1, y1), boxes, nearest.astype(np.int64))

    @property
    def cell_centres_x(self) -> np.ndarray:
        return self.origin[0] + (np.arange(self.shape[0]) + 0.5) * self.resolution

    @property
    def cell_centres_y(self) -> np.ndarray:
        return self.origin[1] + (np.arange(self.shape[1]) + 0.5) * self.resolution

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """True where points (..., 2) lie inside the arena rectangle (closed)."""
        xy = np.asarray(xy, dtype=np.float64)
        return (
            (xy[..., 0] >= self.origin[0])
            & (xy[..., 0] <= self.arena_max[0])
            & (xy[..., 1] >= self.origin[1])
            & (xy[..., 1] <= self.arena_max[1])
        )

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        """Integer cell indices (..., 2) of points, clipped onto the grid."""
        xy = np.asarray(xy, dtype=np.float64)
        ij = np.floor((xy - np.asarray(self.origin)) / self.resolution).astype(np.int64)
        return np.clip(ij, 0, np.asarray(self.shape) - 1)

    def free_cell_of(self, xy: np.ndarray) -> tuple[int, int]:
        """The cell of one point, or the nearest free cell when that one is blocked."""
        i, j = self.cell_of(xy)
        return int(self.nearest_free[0, i, j]), int(self.nearest_free[1, i, j])

    def point_in_obstacle(self, xy: np.ndarray) -> np.ndarray:
        """True where points (..., 2) are inside (or on) an obstacle box."""
        xy = np.asarray(xy, dtype=np.float64)
        hit = np.zeros(xy.shape[:-1], dtype=bool)
        for (bx0, by0), (bx1, by1) in self.obstacles:
            hit |= (xy[..., 0] >= bx0) & (xy[..., 0] <= bx1) & (xy[..., 1] >= by0) & (xy[..., 1] <= by1)
        return hit
