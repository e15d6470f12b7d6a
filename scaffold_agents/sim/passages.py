"""Narrow passages of a room, as the crowd sees them: doorways, corridors, gaps by a pillar.

A free cell of the room grid is *in a passage* when the free run through it,
along x or along y, is narrower than ``width_m``:

    run_x(c) < width_m  or  run_y(c) < width_m

where run_x(c) is the length of the unbroken row of free cells (clearance > 0)
that contains c. A corridor 1.8 m wide has run_y = 1.8 m all along it; a
doorway in a 0.2 m wall has run_y = its gap inside the wall; a cell by a
room's wall has long runs both ways and is no passage. Connected passage cells
form one passage, labelled 1, 2, ...

People give a hovering drone a berth of about 1.2 m (``SocialForceParams``),
so where the way is narrower than twice that they cannot pass one: they wait
before the passage until it is through (:class:`scaffold_agents.sim.humans.Crowd`),
beside its mouth rather than in front of it, as people wait at a door for
somebody to come out: out of the *flow band*, the strip the passage sweeps
along its flow axis (the axis its free runs are long on: x for a corridor
narrow in y, or a doorway in a wall across x), grown by ``clear_m``.
Nor does anyone settle down in one: a person who stops for good (at a goal
somebody else already stands at) stands ``keep_clear_m`` clear of every passage.
Pure geometry on the grid; built once per room.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage


def _runs(free: np.ndarray) -> np.ndarray:
    """(ny, nx) per cell the number of cells in the unbroken free run along axis 1 that holds it (0 if not free)."""
    out = np.zeros(free.shape, dtype=np.int64)
    for r, row in enumerate(free):
        edges = np.flatnonzero(np.diff(np.concatenate([[0], row.astype(np.int8), [0]])))
        for a, b in zip(edges[::2], edges[1::2]):
            out[r, a:b] = b - a
    return out


class Passages:
    """Labels (ny, nx) of the narrow passages on a grid of cell size ``h``, and of the cells near them.

    ``near``: every cell within ``near_m`` of a passage carries its label (the nearest one's),
    so a drone at a passage's mouth counts as in it.
    """

    def __init__(self, clearance: np.ndarray, origin: np.ndarray, h: float, width_m: float, near_m: float,
                 keep_clear_m: float = 1.5, body_clearance_m: float = 0.35) -> None:
        self.origin = np.asarray(origin, dtype=float)
        self.h = float(h)
        free = clearance > 0.0
        cells = width_m / self.h
        narrow = free & ((_runs(free) < cells) | (_runs(free.T).T < cells))
        self.labels, self.count = ndimage.label(narrow)
        distance, (iy, ix) = ndimage.distance_transform_edt(self.labels == 0, return_indices=True)
        self.near = np.where(distance * self.h <= near_m, self.labels[iy, ix], 0) if self.count else self.labels.copy()
        # Where someone may stand for good: keep_clear_m from every passage, with room for a body.
        standable = (distance * self.h >= keep_clear_m) & (clearance >= body_clearance_m)
        if not standable.any():
            standable = clearance >= body_clearance_m
        _, self._standable_index = ndimage.distance_transform_edt(~standable, return_indices=True)
        self._standable = standable
        ny, nx = clearance.shape
        self._centres = self.origin + (np.stack(np.meshgrid(np.arange(nx), np.arange(ny)), axis=-1) + 0.5) * self.h
        self._flow_axis, self._band = self._flow_bands(free)

    def _flow_bands(self, free: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per label (index 0 unused): its flow axis (0: x, 1: y) and its cells' extent across it (lo, hi)."""
        run_x, run_y = _runs(free), _runs(free.T).T
        axis = np.zeros(self.count + 1, dtype=np.int64)
        band = np.zeros((self.count + 1, 2))
        for label in range(1, self.count + 1):
            cells = self.labels == label
            # The flow runs along the longer free runs: a corridor narrow in y flows along x.
            axis[label] = 0 if run_x[cells].mean() >= run_y[cells].mean() else 1
            across = self._centres[cells][:, 1 - axis[label]]
            band[label] = across.min() - self.h / 2, across.max() + self.h / 2
        return axis, band

    def _cells(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u = np.floor((np.asarray(points, dtype=float).reshape(-1, 2) - self.origin) / self.h).astype(np.int64)
        ny, nx = self.labels.shape
        return np.clip(u[:, 1], 0, ny - 1), np.clip(u[:, 0], 0, nx - 1)

    def label_at(self, points: np.ndarray) -> np.ndarray:
        """(N,) the passage each point is in (0: none)."""
        iy, ix = self._cells(points)
        return self.labels[iy, ix]

    def near_label_at(self, points: np.ndarray) -> np.ndarray:
        """(N,) the passage each point is in or next to (0: none)."""
        iy, ix = self._cells(points)
        return self.near[iy, ix]

    def beside_mouth(self, points: np.ndarray, labels: np.ndarray, clear_m: float) -> np.ndarray:
        """(N, 2) each point moved across passage ``labels[i]``'s flow axis to ``clear_m`` outside its flow
        band (to the nearer side), or the point itself if it is out of the band already."""
        points = np.asarray(points, dtype=float).reshape(-1, 2).copy()
        labels = np.asarray(labels, dtype=np.int64).reshape(-1)
        for i, label in enumerate(labels):
            if not 0 < label <= self.count:
                continue
            k = 1 - self._flow_axis[label]  # the coordinate across the flow
            lo, hi = self._band[label]
            u = points[i, k]
            if lo - clear_m < u < hi + clear_m:
                points[i, k] = lo - clear_m if u - lo < hi - u else hi + clear_m
        return points

    def clear_spot(self, points: np.ndarray, taken: np.ndarray | None = None, gap_m: float = 0.6) -> np.ndarray:
        """(N, 2) each point, or where it stands too near a passage (or within ``gap_m`` of a ``taken``
        spot), the nearest cell centre clear of both."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        standable, index = self._standable, self._standable_index
        if len(points) and taken is not None and len(taken):
            gap = np.linalg.norm(self._centres[:, :, None, :] - np.asarray(taken, float)[None, None],
                                 axis=-1).min(axis=2)
            free = standable & (gap >= gap_m)
            if free.any():
                standable = free
                index = ndimage.distance_transform_edt(~free, return_indices=True)[1]
        iy, ix = self._cells(points)
        ok = standable[iy, ix]
        nearest = self._centres[index[0][iy, ix], index[1][iy, ix]]
        return np.where(ok[:, None], points, nearest)
