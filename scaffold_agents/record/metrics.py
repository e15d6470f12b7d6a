"""Scoring a run from ground truth: contacts, separations, TEB violations (docs/metrics.md).

Pure functions on arrays sampled at the lab's truth times ``t`` (shape ``(T,)``):
positions ``(T, N, 3)`` with NaN where a body was missing from a sample.
Every count is of *episodes*: a maximal run of consecutive samples in which
the condition holds counts once, however long it lasts.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

# Numerical slack so a body resting exactly on a boundary is not a contact.
CONTACT_EPS_M = 1e-9


def episodes(flags: np.ndarray) -> np.ndarray:
    """Number of maximal True runs along axis 0 of a ``(T, ...)`` boolean array (shape ``(...)``)."""
    flags = np.asarray(flags, dtype=bool)
    if flags.shape[0] == 0:
        return np.zeros(flags.shape[1:], dtype=int)
    starts = flags[0].astype(int) + np.sum(flags[1:] & ~flags[:-1], axis=0)
    return np.asarray(starts, dtype=int)


def episode_spans(t: np.ndarray, flags: np.ndarray) -> list[tuple[float, float]]:
    """(first, last) sample time of each True run of a ``(T,)`` boolean array."""
    flags = np.asarray(flags, dtype=bool)
    if flags.size == 0:
        return []
    padded = np.concatenate([[False], flags, [False]])
    edges = np.flatnonzero(padded[1:] != padded[:-1])
    return [(float(t[a]), float(t[b - 1])) for a, b in zip(edges[::2], edges[1::2])]


def onsets(flags: np.ndarray) -> list[tuple[int, ...]]:
    """(sample, *index) where each True run of a ``(T, ...)`` boolean array begins."""
    flags = np.asarray(flags, dtype=bool)
    if flags.shape[0] == 0:
        return []
    start = flags.copy()
    start[1:] &= ~flags[:-1]
    return [tuple(int(v) for v in row) for row in np.argwhere(start)]


def pairwise_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances ``(T, A, B)`` between ``(T, A, D)`` and ``(T, B, D)`` points (NaN stays NaN)."""
    return np.linalg.norm(a[:, :, None, :] - b[:, None, :, :], axis=-1)


def robot_robot(positions: np.ndarray, radii: np.ndarray) -> dict:
    """Robot-robot contact: centre distance below the sum of the two body radii.

    Returns ``contacts`` (episodes, all pairs), ``pairs`` {(i, j): episodes},
    ``min_distance_m``, ``min_clearance_m`` (distance minus radii) and the
    per-sample minimum distance ``series`` (NaN where fewer than two robots).
    """
    count = positions.shape[1]
    result: dict = {"contacts": 0, "pairs": {}, "min_distance_m": None, "min_clearance_m": None,
                    "series": np.full(positions.shape[0], np.nan), "onsets": []}
    if count < 2:
        return result
    d = pairwise_distances(positions, positions)
    i, j = np.triu_indices(count, k=1)
    dij = d[:, i, j]  # (T, P)
    reach = radii[i] + radii[j]
    with np.errstate(invalid="ignore"):
        contact = dij < reach - CONTACT_EPS_M
    per_pair = episodes(contact)
    result["pairs"] = {(int(a), int(b)): int(n) for a, b, n in zip(i, j, per_pair) if n}
    result["contacts"] = int(per_pair.sum())
    result["onsets"] = [(k, int(i[p]), int(j[p])) for k, p in onsets(contact)]
    if np.isfinite(dij).any():
        result["min_distance_m"] = float(np.nanmin(dij))
        result["min_clearance_m"] = float(np.nanmin(dij - reach))
        finite = np.isfinite(dij).any(axis=1)
        result["series"][finite] = np.nanmin(dij[finite], axis=1)
    return result


def robot_human(robot_positions: np.ndarray, robot_radii: np.ndarray, human_positions: np.ndarray,
                human_radii: np.ndarray, human_height_m: float) -> dict:
    """Robot-human contact: a human is a vertical cylinder from the floor up to ``human_height_m``.

    Contact when the horizontal centre distance is below robot radius + human
    radius while the robot's centre is below ``human_height_m``. Separations
    are horizontal distances, taken only while the robot is below that height
    (above it the robot cannot touch a human).
    """
    result: dict = {"contacts": 0, "pairs": {}, "min_distance_m": None, "min_clearance_m": None,
                    "series": np.full(robot_positions.shape[0], np.nan), "onsets": []}
    if robot_positions.shape[1] == 0 or human_positions.shape[1] == 0:
        return result
    d = pairwise_distances(robot_positions[..., :2], human_positions[..., :2])  # (T, R, H)
    with np.errstate(invalid="ignore"):
        low = robot_positions[..., 2] < human_height_m  # (T, R)
    d = np.where(low[:, :, None], d, np.nan)
    reach = robot_radii[:, None] + human_radii[None, :]
    with np.errstate(invalid="ignore"):
        contact = d < reach[None] - CONTACT_EPS_M
    per_pair = episodes(contact)
    result["pairs"] = {(int(r), int(h)): int(per_pair[r, h]) for r, h in zip(*np.nonzero(per_pair))}
    result["contacts"] = int(per_pair.sum())
    result["onsets"] = onsets(contact)
    if np.isfinite(d).any():
        result["min_distance_m"] = float(np.nanmin(d))
        result["min_clearance_m"] = float(np.nanmin(d - reach[None]))
        flat = d.reshape(d.shape[0], -1)
        finite = np.isfinite(flat).any(axis=1)
        result["series"][finite] = np.nanmin(flat[finite], axis=1)
    return result


def point_box_distance(points: np.ndarray, box_min: np.ndarray, box_max: np.ndarray) -> np.ndarray:
    """Euclidean distance from points ``(..., 3)`` to an axis-aligned box (0 inside it)."""
    gap = np.maximum(np.maximum(box_min - points, points - box_max), 0.0)
    return np.linalg.norm(gap, axis=-1)


def robot_static(positions: np.ndarray, radii: np.ndarray,
                 boxes: Sequence[tuple[Sequence[float], Sequence[float]]]) -> dict:
    """Robot-static contact: the robot's body sphere intersects an obstacle box.

    ``boxes`` is a list of (min, max) corners. ``min_clearance_m`` is the
    smallest distance from a robot's surface to any box (negative: inside).
    """
    result: dict = {"contacts": 0, "pairs": {}, "min_clearance_m": None,
                    "series": np.full(positions.shape[0], np.nan), "onsets": []}
    if not boxes or positions.shape[1] == 0:
        return result
    clearance = np.stack([point_box_distance(positions, np.asarray(lo, float), np.asarray(hi, float))
                          for lo, hi in boxes], axis=-1) - radii[None, :, None]  # (T, R, B)
    with np.errstate(invalid="ignore"):
        contact = clearance < -CONTACT_EPS_M
    per_pair = episodes(contact)
    result["pairs"] = {(int(r), int(b)): int(per_pair[r, b]) for r, b in zip(*np.nonzero(per_pair))}
    result["contacts"] = int(per_pair.sum())
    result["onsets"] = onsets(contact)
    if np.isfinite(clearance).any():
        result["min_clearance_m"] = float(np.nanmin(clearance))
        flat = clearance.reshape(clearance.shape[0], -1)
        finite = np.isfinite(flat).any(axis=1)
        result["series"][finite] = np.nanmin(flat[finite], axis=1)
    return result


def interpolate_path(times: np.ndarray, positions: np.ndarray, t: np.ndarray) -> np.ndarray:
    """A plan's reference at times ``t``: linear between its points, held at its last point
    after its end (plans end in a hover), NaN before its first point."""
    t = np.asarray(t, dtype=float)
    out = np.empty((t.size, 3))
    for axis in range(3):
        out[:, axis] = np.interp(t, times, positions[:, axis])
    out[t < times[0]] = np.nan
    return out


def plan_in_force_index(made_at: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Index of the plan in force at each ``t``: the latest ``made_at <= t`` (-1: none yet).

    ``made_at`` must be sorted ascending.
    """
    return np.searchsorted(made_at, t, side="right") - 1


def teb_check(t: np.ndarray, truth: np.ndarray, airborne: np.ndarray, plans: Sequence, tol: float = 1e-6) -> dict:
    """TEB violations of one robot.

    ``plans``: objects with ``made_at``, ``times``, ``positions``, ``teb``
    (3,) and ``state``, sorted by ``made_at``. At each truth sample where the
    robot is airborne and a nominal/fallback plan is in force (and has started),
    the truth position must be within the plan's TEB of its reference on every
    axis. Returns ``violations`` (episodes), ``checked_s`` (time covered),
    ``max_excess_m`` (worst overshoot beyond the TEB, per axis max) and
    ``spans`` (start, end) of each episode.
    """
    result = {"violations": 0, "checked_samples": 0, "checked_s": 0.0, "max_excess_m": 0.0,
              "max_error_ratio": 0.0, "spans": []}
    if not plans or t.size == 0:
        return result
    made = np.array([p.made_at for p in plans])
    index = plan_in_force_index(made, t)
    reference = np.full((t.size, 3), np.nan)
    teb = np.full((t.size, 3), np.nan)
    flyable = np.zeros(t.size, dtype=bool)
    for k in np.unique(index[index >= 0]):
        plan = plans[k]
        if plan.state in ("grounded", "estopped"):
            continue
        where = np.flatnonzero(index == k)
        reference[where] = interpolate_path(plan.times, plan.positions, t[where])
        teb[where] = plan.teb
        flyable[where] = True
    with np.errstate(invalid="ignore"):
        checked = airborne & flyable & np.isfinite(reference).all(axis=1) & np.isfinite(truth).all(axis=1)
        error = np.abs(truth - reference)
        excess = np.where(checked[:, None], error - teb, -np.inf)
        violated = checked & (excess > tol).any(axis=1)
    result["violations"] = int(episodes(violated))
    result["checked_samples"] = int(checked.sum())
    if t.size > 1:
        dt = np.diff(t, append=t[-1])
        result["checked_s"] = float(np.sum(dt[checked]))
    if checked.any():
        result["max_excess_m"] = float(max(0.0, np.max(excess[checked])))
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(teb > 0, error / teb, np.where(error > tol, np.inf, 0.0))
        result["max_error_ratio"] = float(np.max(ratio[checked]))
    result["spans"] = episode_spans(t, violated)
    return result


def percentile(values: Sequence[float] | np.ndarray, q: float) -> float | None:
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    return float(np.percentile(values, q)) if values.size else None
