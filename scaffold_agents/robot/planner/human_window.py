"""Human risk inside the prediction window, sampled densely and queried once per cycle.

Humans are columns from the floor to ``human_height``; the robot's box meets
one when its centre is inside the footprint (TEB + body radius + human
radius) and the box's bottom is below the human's top. The predictor answers
``P(some human's centre in a box at time t)`` (an upper bound on the true
probability) and, optionally, the same per human.

Dense in time. A segment of duration ``T`` is cut into ``S = ceil(T / step)``
slices of ``delta = T / S``. Each slice is probed twice, just inside its two
ends, with the footprint grown by ``(v_p + v_h) delta`` per axis: in a slice
the robot moves at most ``v_p delta`` and a human at most ``v_h delta``, so a
human inside the true footprint at any instant of the slice is inside the
grown footprint at both probes. Two probes rather than one midpoint because a
grid predictor is only time-consistent *between* its own steps: the real one
returns a step's own value at the step instant and a larger, dilated bound
just off it (``human_pred/risk.py``), so every instant of the slice must share
a step interval with a probe; with steps at least ``delta`` apart one of the
two always does, except within ``PROBE_INSET_S`` of a slice's end, where a step
instant may fall between the end and the probe: there the neighbouring slice's
probe shares the instant's step interval, and a path's slices are contiguous (its
segments follow one another, the committed prefix comes before the window), so
the path's bound still covers it. Per human the slice bound is the larger probe; humans
combine by noisy-OR. With only the combined risk, ``1 - (1 - r_a)(1 - r_b)``
bounds the same thing (each human's probes are in there).

Exposure. For the escape, ``sum_slices (risk - P_th)^+ delta`` over the window.
With ``standing``, each slice's risk is the larger of the prediction's at the
slice's time and at ``t_ref``: the person may also stay where they are now.
The escape needs that second hypothesis because it runs exactly when the
prediction has been failing. A person who stops or sidesteps (to dodge the
drone, at a wall) looks irrational to the goal-directed model, so beta falls
and the predicted mass spreads away from where they stand. Least exposure
under that spread alone can steer the drone through the spot the person
stands on. A held human does not move within a slice, so its footprint grows
by the robot's ``v_p delta`` only, and both probes ask for time ``t_ref``.

Only segments that can start inside the window (from nodes the robot can
reach by then) are queried, all in one call.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scaffold_agents.robot.planner.problem import PlannerConfig, RiskFn

# How far inside a slice's ends its probes sit: off the ends' own step instants (where a
# grid predictor answers its undilated step value), and small next to any slice.
PROBE_INSET_S = 1e-4


@dataclass(frozen=True, eq=False)
class RiskTables:
    risk: np.ndarray  # (K, E) worst slice risk of edge e in layer k (inf where not queried)
    exposure: np.ndarray  # (K, E)
    queries: int


def segment_samples(
    p0: np.ndarray, p1: np.ndarray, t0: np.ndarray, t1: np.ndarray, step: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Slice midpoints of many segments at once.

    Returns (segment index (Q,), positions (Q, 3), times (Q,), slice length (Q,)).
    """
    durations = t1 - t0
    slices = np.maximum(1, np.ceil(durations / step - 1e-9)).astype(np.int64)
    seg = np.repeat(np.arange(p0.shape[0]), slices)
    first = np.repeat(np.cumsum(slices) - slices, slices)
    j = np.arange(seg.shape[0]) - first
    frac = (j + 0.5) / slices[seg]
    positions = p0[seg] + (p1[seg] - p0[seg]) * frac[:, None]
    times = t0[seg] + durations[seg] * frac
    return seg, positions, times, (durations / slices)[seg]


def slice_probes(
    positions: np.ndarray, times: np.ndarray, slice_s: np.ndarray, velocity: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The two probes of each slice (centred at ``times``), just inside its ends: (2Q, 3), (2Q,).

    Rows ``[0, Q)`` are the early probes, ``[Q, 2Q)`` the late ones.
    """
    inset = np.minimum(1e-4, slice_s / 4.0)
    offset = slice_s / 2.0 - inset
    early_t, late_t = times - offset, times + offset
    early_p = positions - velocity * offset[:, None]
    late_p = positions + velocity * offset[:, None]
    return np.concatenate([early_p, late_p]), np.concatenate([early_t, late_t])


def query_risk(
    risk: RiskFn,
    positions: np.ndarray,
    times_abs: np.ndarray,
    slice_s: np.ndarray,
    own_half_width: np.ndarray,
    speed_mps: float,
    config: PlannerConfig,
    velocity: np.ndarray | None = None,
    per_human: RiskFn | None = None,
    held_at: float | None = None,
) -> np.ndarray:
    """The risk bound of each slice (0 where the robot's box is above every human).

    ``positions`` / ``times_abs``: slice centres; ``velocity``: the robot's velocity in
    each slice (0 when omitted). ``held_at``: the humans held at their distribution of that
    absolute time instead (both probes ask for it; only the robot moves within a slice).
    NaN from the predictor counts as 1.
    """
    out = np.zeros(positions.shape[0])
    relevant = positions[:, 2] - own_half_width[2] < config.human_height_m
    if not relevant.any():
        return out
    n = int(relevant.sum())
    vel = np.zeros((n, 3)) if velocity is None else velocity[relevant]
    probe_p, probe_t = slice_probes(positions[relevant], times_abs[relevant], slice_s[relevant], vel)
    v_h = config.human_speed_mps
    if held_at is not None:
        probe_t, v_h = np.full_like(probe_t, held_at), 0.0
    grow = (speed_mps + v_h) * slice_s[relevant]
    footprint = own_half_width[:2] + config.human_radius_m
    half_width = np.tile(footprint[None, :] + grow[:, None], (2, 1))
    if per_human is not None:
        values = np.asarray(per_human(probe_p[:, :2], probe_t, half_width), dtype=np.float64)
        if values.ndim != 2 or values.shape[1] != 2 * n:
            raise ValueError(f"per-human risk returned shape {values.shape} for {2 * n} queries")
        values = np.clip(np.where(np.isfinite(values), values, 1.0), 0.0, 1.0)
        worst = np.maximum(values[:, :n], values[:, n:])  # (H, n): each human's larger probe
        bound = 1.0 - np.prod(1.0 - worst, axis=0)
    else:
        values = np.asarray(risk(probe_p[:, :2], probe_t, half_width), dtype=np.float64).reshape(-1)
        if values.shape[0] != 2 * n:
            raise ValueError(f"risk function returned {values.shape[0]} values for {2 * n} queries")
        values = np.clip(np.where(np.isfinite(values), values, 1.0), 0.0, 1.0)
        bound = 1.0 - (1.0 - values[:n]) * (1.0 - values[n:])
    out[relevant] = bound
    return out


def window_risk_tables(
    risk: RiskFn | None,
    node_pos: np.ndarray,
    e_src: np.ndarray,
    e_dst: np.ndarray,
    e_reach: np.ndarray,
    source_layer: np.ndarray,
    t_layers: np.ndarray,
    window_end: float,
    t_ref: float,
    own_half_width: np.ndarray,
    speed_mps: float,
    config: PlannerConfig,
    extra: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None,
    per_human: RiskFn | None = None,
    standing: bool = False,
) -> tuple[RiskTables, np.ndarray | None]:
    """Risk and exposure of every edge that can be used in each window layer.

    ``source_layer[v]``: the first layer at which node v can be reached at all
    (Chebyshev distance over speed); edge e is queried in layer k only when its
    source can be there. ``extra`` = (positions, times_rel, slice_s, velocities) of
    more slices (the committed prefix) evaluated in the same call; their risks are
    returned second. ``per_human``: the predictor's per-human query, for the tighter bound.
    ``standing``: each window slice also counts the humans held where they are at ``t_ref``
    (the escape's cost; see the module docstring).
    """
    K = t_layers.shape[0] - 1
    E = e_src.shape[0]
    risk_table = np.zeros((K, E))
    exposure = np.zeros((K, E))
    if risk is None or K == 0:
        return RiskTables(risk_table, exposure, 0), None
    ks, es = np.nonzero(e_reach[:K].astype(bool) & (source_layer[e_src][None, :] <= np.arange(K)[:, None]))
    risk_table[:] = np.inf  # never used: a source that cannot be there has no label
    exposure[:] = np.inf
    t0 = t_layers[ks]
    t1 = t_layers[ks + 1]
    p0, p1 = node_pos[e_src[es]], node_pos[e_dst[es]]
    seg, pos, times, slice_s = segment_samples(p0, p1, t0, t1, config.human_check_step_s)
    velocity = ((p1 - p0) / np.maximum(t1 - t0, 1e-12)[:, None])[seg]
    in_window = times - slice_s / 2.0 < window_end
    n_main = int(in_window.sum())
    all_pos = pos[in_window]
    all_t = times[in_window]
    all_slice = slice_s[in_window]
    all_vel = velocity[in_window]
    if extra is not None:
        all_pos = np.concatenate([all_pos, extra[0]])
        all_t = np.concatenate([all_t, extra[1]])
        all_slice = np.concatenate([all_slice, extra[2]])
        all_vel = np.concatenate([all_vel, extra[3]])
    values = query_risk(risk, all_pos, all_t + t_ref, all_slice, own_half_width, speed_mps, config, all_vel, per_human)
    sample_risk = np.zeros(seg.shape[0])
    sample_risk[in_window] = values[:n_main]
    if standing:
        held = query_risk(risk, all_pos[:n_main], all_t[:n_main] + t_ref, all_slice[:n_main], own_half_width,
                          speed_mps, config, all_vel[:n_main], per_human, held_at=t_ref)
        sample_risk[in_window] = np.maximum(sample_risk[in_window], held)
    worst = np.zeros(ks.shape[0])
    np.maximum.at(worst, seg, sample_risk)
    excess = np.zeros(ks.shape[0])
    np.add.at(excess, seg, np.maximum(sample_risk - config.p_th, 0.0) * slice_s)
    risk_table[ks, es] = worst
    exposure[ks, es] = excess
    return RiskTables(risk_table, exposure, 2 * int(all_pos.shape[0])), (values[n_main:] if extra is not None else None)
