"""Hard contact constraints for the crowd's bodies (numba: a Gauss-Seidel sweep is a loop over pairs).

Bodies are discs on the floor. One sweep separates overlapping people (each
moves half the overlap), then takes every person out of the fixed discs
(drones standing on the floor), the obstacle boxes and the outside of the
arena. Fixed things go last in a sweep, so when constraints conflict (a
person squeezed between a neighbour and a wall) it is the people that
overlap, never a person and a wall or a parked drone.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _separate_people(pos, radius):
    moved = False
    n = pos.shape[0]
    for i in range(n):
        for j in range(i + 1, n):
            dx = pos[i, 0] - pos[j, 0]
            dy = pos[i, 1] - pos[j, 1]
            reach = radius[i] + radius[j]
            if abs(dx) >= reach or abs(dy) >= reach:
                continue
            dist = np.sqrt(dx * dx + dy * dy)
            gap = reach - dist
            if gap <= 0:
                continue
            if dist > 1e-9:
                ux, uy = dx / dist, dy / dist
            else:
                # Coincident (people given the same start): a direction per pair, golden-angle apart,
                # so that a cluster spreads round the point instead of along one line.
                angle = 2.399963 * (i + j)
                ux, uy = np.cos(angle), np.sin(angle)
            pos[i, 0] += 0.5 * gap * ux
            pos[i, 1] += 0.5 * gap * uy
            pos[j, 0] -= 0.5 * gap * ux
            pos[j, 1] -= 0.5 * gap * uy
            moved = True
    return moved


@njit(cache=True)
def _leave_discs(pos, radius, discs, disc_radius):
    moved = False
    for i in range(pos.shape[0]):
        for k in range(discs.shape[0]):
            dx = pos[i, 0] - discs[k, 0]
            dy = pos[i, 1] - discs[k, 1]
            reach = radius[i] + disc_radius[k]
            dist = np.sqrt(dx * dx + dy * dy)
            if dist >= reach:
                continue
            if dist > 1e-9:
                pos[i, 0] = discs[k, 0] + dx / dist * reach
                pos[i, 1] = discs[k, 1] + dy / dist * reach
            else:
                pos[i, 0] = discs[k, 0] + reach
            moved = True
    return moved


@njit(cache=True)
def _leave_boxes_and_arena(pos, radius, boxes, arena_min, arena_max):
    moved = False
    for i in range(pos.shape[0]):
        r = radius[i]
        for k in range(boxes.shape[0]):
            lo, hi = boxes[k, 0], boxes[k, 1]
            nx = min(max(pos[i, 0], lo[0]), hi[0])
            ny = min(max(pos[i, 1], lo[1]), hi[1])
            dx, dy = pos[i, 0] - nx, pos[i, 1] - ny
            dist = np.sqrt(dx * dx + dy * dy)
            if dist >= r:
                continue
            moved = True
            if dist > 1e-9:
                pos[i, 0] = nx + dx / dist * r
                pos[i, 1] = ny + dy / dist * r
                continue
            # Inside: leave through the nearest face.
            best, axis, value = np.inf, 0, 0.0
            for a in range(2):
                if pos[i, a] - lo[a] < best:
                    best, axis, value = pos[i, a] - lo[a], a, lo[a] - r
                if hi[a] - pos[i, a] < best:
                    best, axis, value = hi[a] - pos[i, a], a, hi[a] + r
            pos[i, axis] = value
        for a in range(2):
            clamped = min(max(pos[i, a], arena_min[a] + r), arena_max[a] - r)
            if clamped != pos[i, a]:
                pos[i, a] = clamped
                moved = True
    return moved


@njit(cache=True)
def resolve_contacts(pos, radius, discs, disc_radius, boxes, arena_min, arena_max, sweeps):
    """Move bodies (in place) until nothing overlaps or ``sweeps`` run out; returns the sweeps that moved something."""
    count = 0
    for _ in range(sweeps):
        moved = _separate_people(pos, radius)
        moved = _leave_discs(pos, radius, discs, disc_radius) or moved
        moved = _leave_boxes_and_arena(pos, radius, boxes, arena_min, arena_max) or moved
        if not moved:
            break
        count += 1
    return count
