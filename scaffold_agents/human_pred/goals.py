"""Candidate goals from recorded walks: where people enter and leave the scene.

A deployment reads its goals off the map (doors, exits, desks). When only
trajectories are known, the same points show up as the two ends of the tracks
that cross the scene: each track's first and last positions are collected
(tracks that barely move are skipped: standing is not a goal), grouped by
average-linkage clustering with a distance cut, and every group holding at
least ``min_share`` of all end points becomes a goal: at the group's outer
edge, where people leave the view (see :func:`infer_goals`).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy.cluster.hierarchy import fcluster, linkage


def track_ends(tracks: Sequence[np.ndarray], min_travel_m: float = 1.5) -> np.ndarray:
    """(2 n, 2) first and last points of every track that moved at least ``min_travel_m``."""
    ends = []
    for track in tracks:
        track = np.asarray(track, dtype=np.float64).reshape(-1, 2)
        if len(track) >= 2 and np.linalg.norm(track[-1] - track[0]) >= min_travel_m:
            ends.append(track[0])
            ends.append(track[-1])
    return np.asarray(ends, dtype=np.float64).reshape(-1, 2)


def infer_goals(
    tracks: Sequence[np.ndarray],
    cluster_distance_m: float = 3.0,
    min_share: float = 0.02,
    max_goals: int = 8,
    min_travel_m: float = 1.5,
    outward_quantile: float | None = 1.0,
) -> np.ndarray:
    """(G, 2) candidate goals, most used first; raises ValueError when no track crosses the scene.

    People leave the view at the far side of an exit area, not at its middle, and
    a modelled walker stops at its goal; so with ``outward_quantile`` each goal is
    moved from the group's mean outward (away from the centre of all end points)
    to that quantile of the group's spread along that direction (1.0: the
    farthest point where anyone was still seen). ``None`` keeps the means.
    """
    ends = track_ends(tracks, min_travel_m)
    if len(ends) < 2:
        raise ValueError("no track moves far enough to show where people enter or leave")
    labels = fcluster(linkage(ends, method="average"), cluster_distance_m, criterion="distance")
    counts = np.bincount(labels)
    order = [label for label in np.argsort(-counts, kind="stable") if counts[label] > 0]
    centre = ends.mean(axis=0)

    def place(points: np.ndarray) -> np.ndarray:
        mean = points.mean(axis=0)
        outward = mean - centre
        norm = np.linalg.norm(outward)
        if outward_quantile is None or norm < 1e-9 or len(points) < 2:
            return mean
        outward /= norm
        along = (points - mean) @ outward
        return mean + max(0.0, float(np.quantile(along, outward_quantile))) * outward

    chosen = [label for label in order if counts[label] >= min_share * len(ends)] or order[:1]
    return np.asarray([place(ends[labels == label]) for label in chosen[:max_goals]])
