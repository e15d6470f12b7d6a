"""Where to fly when the goal cannot be had now: out of people's way, or down next to a blocked pad.

People's ways. With the room's doors ``a, b`` (the predictor's candidate goals)
and the walking distance ``d_a(x)`` from a point to a door around the
obstacles, a person walking from ``a`` to ``b`` through ``x`` walks

    detour_ab(x) = d_a(x) + d_b(x) - d_a(b)  >= 0

further than they must. It is 0 on every shortest way between two doors, so
doorways, corridors and the lines between doors all have detour 0, and it
grows as ``x`` moves aside. The *traffic* at ``x`` is the share of door
pairs with ``detour_ab(x) < W``: the people who pass within about ``W / 2``
of it on their way, if every pair of doors is as likely.

Waiting place. Among the free candidate points near the robot and clear of
the people predicted now, the one that trades flight distance against
traffic best: a robot that cannot reach its goal waits there instead of
where it happens to be, which may be a doorway.

Landing spot. When a person stands on or next to the robot's pad, the robot
may land on the nearest free spot within the landing radius: candidate points
on a square grid around the pad, statically free, away from the other robots'
pads, and clear of the people predicted there.

Everything here is geometry on arrays; the caller supplies the distances,
the static checks and the risk queries.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def pair_detours(to_doors: np.ndarray, between_doors: np.ndarray) -> np.ndarray:
    """(pairs, P) ``d_a(x) + d_b(x) - d_a(b)`` for every pair of doors a < b with a way between them.

    ``to_doors`` (G, P) and ``between_doors`` (G, G) are walking distances; a point
    that cannot reach a door gets an infinite detour for its pairs.
    """
    to_doors = np.asarray(to_doors, dtype=np.float64)
    between = np.asarray(between_doors, dtype=np.float64)
    a, b = np.triu_indices(between.shape[0], 1)
    usable = np.isfinite(between[a, b])
    a, b = a[usable], b[usable]
    with np.errstate(invalid="ignore"):
        detour = to_doors[a] + to_doors[b] - between[a, b][:, None]
    return np.maximum(np.where(np.isfinite(detour), detour, np.inf), 0.0)


def people_traffic(to_doors: np.ndarray, between_doors: np.ndarray, detour_m: float) -> np.ndarray:
    """(P,) the share of door pairs whose people pass ``x`` with a detour under ``detour_m``.

    0: no one going between two doors comes that close; 1: everyone does (a doorway
    between the only two rooms). With fewer than two doors nobody passes anywhere.
    """
    detours = pair_detours(to_doors, between_doors)
    if detours.shape[0] == 0:
        return np.zeros(np.asarray(to_doors).shape[1])
    return (detours < detour_m).mean(axis=0)


@dataclass(frozen=True)
class WaitingMap:
    """Candidate waiting points (P, 2), whether each is statically free (P,), and their people traffic (P,)."""

    points: np.ndarray
    free: np.ndarray
    traffic: np.ndarray

    def __post_init__(self) -> None:
        if not (self.points.ndim == 2 and self.points.shape[1] == 2 and self.free.shape == self.traffic.shape
                == (self.points.shape[0],)):
            raise ValueError("a waiting map needs points (P, 2), free (P,) and traffic (P,)")


def waiting_place(waiting: WaitingMap, position_xy: np.ndarray, goal_xy: np.ndarray, crowded: np.ndarray,
                  reach_m: float = 3.0, metres_per_traffic: float = 4.0, must_pass: float = 0.5) -> np.ndarray | None:
    """The free, uncrowded waiting point (2,) near the robot with the least traffic, or None.

    Where at least ``must_pass`` of the door pairs pass (a doorway, a corridor, the one way
    between two rooms) is never a waiting place while any other is usable: people cannot
    walk round a drone there, however short the robot's flight to it.

    Near: within ``reach_m`` of the robot (then twice that, then anywhere), so a robot waits
    on its own side of a doorway rather than across the room. Among those the cost is
    ``metres_per_traffic * traffic + |p - x| + |p - goal| / 4``: a place every tenth pair
    of doors passes is worth 0.4 m more of flight (the default), and ties go toward the goal.
    ``crowded`` (P,): candidates that people are predicted at now.
    """
    usable = waiting.free & ~np.asarray(crowded, dtype=bool)
    if not usable.any():
        return None
    if (usable & (waiting.traffic < must_pass)).any():
        usable &= waiting.traffic < must_pass
    here = np.linalg.norm(waiting.points - np.asarray(position_xy)[None, :2], axis=1)
    there = np.linalg.norm(waiting.points - np.asarray(goal_xy)[None, :2], axis=1)
    cost = metres_per_traffic * waiting.traffic + here + 0.25 * there
    for limit in (reach_m, 2.0 * reach_m, np.inf):
        near = usable & (here <= limit)
        if near.any():
            return waiting.points[int(np.argmin(np.where(near, cost, np.inf)))].copy()
    return None


def near_any(points: np.ndarray, others: np.ndarray, gap_m: float) -> np.ndarray:
    """(P,) whether each point (P, 2) is within ``gap_m`` (per axis) of any of ``others`` (Q, 2)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    others = np.asarray(others, dtype=np.float64).reshape(-1, 2)
    if others.size == 0:
        return np.zeros(points.shape[0], dtype=bool)
    return (np.abs(points[:, None, :] - others[None, :, :]).max(axis=2) < gap_m).any(axis=1)


def landing_candidates(pad_xy: np.ndarray, radius_m: float, step_m: float) -> np.ndarray:
    """Points (N, 2) of a square grid of ``step_m`` around the pad within ``radius_m``, nearest first, pad excluded."""
    if not (radius_m > 0 and step_m > 0):
        return np.zeros((0, 2))
    n = int(np.floor(radius_m / step_m))
    offsets = step_m * np.arange(-n, n + 1)
    dx, dy = np.meshgrid(offsets, offsets, indexing="ij")
    grid = np.column_stack([dx.ravel(), dy.ravel()])
    dist = np.hypot(grid[:, 0], grid[:, 1])
    keep = (dist > 1e-9) & (dist <= radius_m + 1e-9)
    order = np.lexsort((np.arctan2(grid[keep, 1], grid[keep, 0]), dist[keep]))
    return np.asarray(pad_xy, dtype=np.float64)[None, :2] + grid[keep][order]


def landing_spot(candidates: np.ndarray, free: np.ndarray, crowded: np.ndarray, other_pads: np.ndarray,
                 pad_clearance_m: float) -> np.ndarray | None:
    """The first candidate (nearest the pad) that is free, uncrowded and ``pad_clearance_m`` from every other pad."""
    candidates = np.asarray(candidates, dtype=np.float64).reshape(-1, 2)
    ok = np.asarray(free, dtype=bool) & ~np.asarray(crowded, dtype=bool)
    ok &= ~near_any(candidates, other_pads, pad_clearance_m)
    hits = np.nonzero(ok)[0]
    return candidates[hits[0]].copy() if hits.size else None
