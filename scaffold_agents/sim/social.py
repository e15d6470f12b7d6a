"""The crowd's social forces, one compiled pass over people, drones and walls (the model: ``sim/humans.py``).

In numpy the pairwise terms are a dozen (H, H) temporaries per step, and at
the lab's crowd sizes the per-call overhead, not the arithmetic, is the cost;
one loop nest does it all in a few microseconds.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _people(i, pos, radius, e, same_group, strength, scale, companion_scale, anisotropy):
    """Push on i from everyone else, and the part of it from people ahead (whom i sidesteps)."""
    ax = ay = ahead = 0.0
    for j in range(pos.shape[0]):
        if j == i:
            continue
        dx, dy = pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1]
        d = math.sqrt(dx * dx + dy * dy)
        ux, uy = dx / max(d, 1e-9), dy / max(d, 1e-9)
        reach = radius[i] + radius[j]
        magnitude = strength * math.exp((reach - d) / (companion_scale if same_group[i, j] else scale))
        cos_phi = -(ux * e[i, 0] + uy * e[i, 1])  # j ahead of i: cos_phi > 0
        w = magnitude * (anisotropy + (1 - anisotropy) * (1 + cos_phi) / 2)
        ax += w * ux
        ay += w * uy
        if cos_phi > 0 and not same_group[i, j]:
            ahead += w
    return ax, ay, ahead


@njit(cache=True)
def _drones(i, pos, radius, e, robots, strength, scale, robot_radius):
    ax = ay = ahead = 0.0
    for k in range(robots.shape[0]):
        dx, dy = pos[i, 0] - robots[k, 0], pos[i, 1] - robots[k, 1]
        d = math.sqrt(dx * dx + dy * dy)
        ux, uy = dx / max(d, 1e-9), dy / max(d, 1e-9)
        magnitude = strength[k] * math.exp((radius[i] + robot_radius - d) / scale[k])
        ax += magnitude * ux
        ay += magnitude * uy
        if -(ux * e[i, 0] + uy * e[i, 1]) > 0:
            ahead += magnitude
    return ax, ay, ahead


@njit(cache=True)
def _walls(i, pos, radius, boxes, arena_min, arena_max, strength, scale):
    ax = ay = 0.0
    r = radius[i]
    for k in range(boxes.shape[0]):
        nx = min(max(pos[i, 0], boxes[k, 0, 0]), boxes[k, 1, 0])
        ny = min(max(pos[i, 1], boxes[k, 0, 1]), boxes[k, 1, 1])
        dx, dy = pos[i, 0] - nx, pos[i, 1] - ny
        d = math.sqrt(dx * dx + dy * dy)
        if d < 1e-9:  # inside (only after a hard push): away from the box's centre
            dx = pos[i, 0] - (boxes[k, 0, 0] + boxes[k, 1, 0]) / 2
            dy = pos[i, 1] - (boxes[k, 0, 1] + boxes[k, 1, 1]) / 2
            norm, d = max(math.sqrt(dx * dx + dy * dy), 1e-9), 0.0
        else:
            norm = d
        magnitude = strength * math.exp((r - d) / scale)
        ax += magnitude * dx / norm
        ay += magnitude * dy / norm
    ax += strength * (math.exp((r - (pos[i, 0] - arena_min[0])) / scale)
                      - math.exp((r - (arena_max[0] - pos[i, 0])) / scale))
    ay += strength * (math.exp((r - (pos[i, 1] - arena_min[1])) / scale)
                      - math.exp((r - (arena_max[1] - pos[i, 1])) / scale))
    return ax, ay


@njit(cache=True)
def social_accel(pos, radius, e, walking, same_group, robots, robot_strength, robot_scale, robot_radius,
                 boxes, arena_min, arena_max, human_strength, human_scale, companion_scale, anisotropy,
                 side_step, wall_strength, wall_scale):
    """(H, 2) acceleration on each person from other people, drones, obstacle boxes and arena walls,
    with the sidestep to the right (of heading ``e``) for those walking past someone or a drone ahead."""
    n = pos.shape[0]
    out = np.zeros((n, 2))
    for i in range(n):
        px, py, p_ahead = _people(i, pos, radius, e, same_group, human_strength, human_scale, companion_scale,
                                  anisotropy)
        dx, dy, d_ahead = _drones(i, pos, radius, e, robots, robot_strength, robot_scale, robot_radius)
        wx, wy = _walls(i, pos, radius, boxes, arena_min, arena_max, wall_strength, wall_scale)
        side = side_step * (p_ahead + d_ahead) if walking[i] else 0.0
        out[i, 0] = px + dx + wx + side * e[i, 1]
        out[i, 1] = py + dy + wy - side * e[i, 0]
    return out
