"""An independent dense-time checker for plans: the contract of docs/safety.md, sampled.

It shares nothing with the search but the meaning of a trajectory (straight
segments, hover after the last sample). It samples every ``sample_dt``
seconds (plus every breakpoint) and, so that passing at samples means passing
in continuous time, grows every box by how far things can move in half a
sample (Lipschitz margin): own reference ``v_p delta / 2``, a peer's
``v_j delta / 2`` per axis and as much again for its growing set.

What it checks, for a plan answering a :class:`PlanRequest`:

- shape: starts at ``t_now`` where the robot's reference is, the kept
  commitment of the previous plan is unchanged, promises never shrink,
  per-axis speed <= v_p, ends at rest;
- static: the own box (TEB + body radius + clearance) stays in the arena
  (the floor only matters off the pads: vertical motion at the first or last
  xy may touch it) and off every obstacle;
- peers, on the newly committed piece ``[t_s, committed_until]``: off every
  peer's possible-position box X_j (all priorities); afterwards off every
  fresh higher-priority peer's age-inflated tube and every gone peer's X_j;
- humans (optional): the predicted risk in the footprint (TEB + body radius +
  human radius, where the robot is below the humans' height) at every sample
  of ``[t_s, window end]`` is <= P_th.

The robot process can call it before flying a plan (``until`` bounds the
work). The tests use it as the oracle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scaffold_agents.robot.planner.problem import PeerPlan, Plan, PlannerConfig, PlanRequest


@dataclass(frozen=True)
class Violation:
    kind: str
    time: float
    detail: str

    def __str__(self) -> str:
        return f"{self.kind} at t={self.time:.3f}: {self.detail}"


def _peer_speed(peer: PeerPlan) -> float:
    trajectory = peer.trajectory
    fastest = 0.0
    if len(trajectory) > 1:
        fastest = float((np.abs(np.diff(trajectory.positions, axis=0)) / np.diff(trajectory.times)[:, None]).max())
    return max(float(peer.speed_mps), fastest)


def _committed_box(peer: PeerPlan, sample_dt: float) -> tuple[np.ndarray, np.ndarray]:
    trajectory = peer.trajectory
    t0 = trajectory.times[0]
    c = max(peer.committed_until, t0)
    times = np.concatenate([np.arange(t0, c, sample_dt), [c],
                            trajectory.times[(trajectory.times >= t0) & (trajectory.times <= c)]])
    points = trajectory.position_at(times)
    return points.min(axis=0), points.max(axis=0)


def _overlap(center: np.ndarray, own: np.ndarray, lo: np.ndarray, hi: np.ndarray, other: np.ndarray) -> np.ndarray:
    """Rows where box center +- own overlaps [lo - other, hi + other] on all axes (open)."""
    return np.all((center + own > lo - other) & (center - own < hi + other), axis=-1)


def check_plan(
    request: PlanRequest,
    plan: Plan,
    config: PlannerConfig,
    *,
    check_humans: bool = True,
    check_priority: bool = True,
    sample_dt: float = 0.01,
    clearance_m: float | None = None,
    until: float | None = None,
) -> list[Violation]:
    """Every way ``plan`` breaks the contract (empty when it holds).

    ``check_humans`` / ``check_priority``: leave out what an "escape" result
    says it relaxed (``PlanResult.relaxed``); everything else always applies.
    """
    out: list[Violation] = []
    trajectory = plan.trajectory
    t_now = float(request.t_now)
    v_p = float(request.speed_mps)
    # The contract is "no overlap": zero clearance by default. The planner keeps
    # config.clearance_m on top, which covers this checker's sampling margins.
    clearance = 0.0 if clearance_m is None else clearance_m
    previous = request.previous

    # -- shape
    if abs(trajectory.start_time - t_now) > 1e-6:
        out.append(Violation("start", trajectory.start_time,
                             f"plan starts at {trajectory.start_time}, not t_now {t_now}"))
    expected_start = previous.trajectory.position_at(t_now) if previous is not None else request.position
    if np.abs(trajectory.positions[0] - expected_start).max() > 1e-5:
        out.append(Violation("start", t_now,
                             f"plan starts at {trajectory.positions[0]}, the reference is at {expected_start}"))
    if len(trajectory) > 1:
        speeds = np.abs(np.diff(trajectory.positions, axis=0)) / np.diff(trajectory.times)[:, None]
        worst = int(np.argmax(speeds.max(axis=1)))
        if speeds[worst].max() > v_p * (1 + 1e-5) + 1e-5:  # absolute-time rounding: ~1e-6 m over short segments
            out.append(Violation("speed", float(trajectory.times[worst]), f"{speeds[worst].max():.4f} m/s > {v_p}"))
    if np.abs(trajectory.velocities[-1]).max() > 1e-12:
        out.append(Violation("hover", trajectory.end_time, "last velocity is not zero"))
    t_new = t_now
    if previous is not None:
        t_new = max(t_now, float(previous.committed_until))
        if plan.committed_until < previous.committed_until - 1e-9:
            out.append(Violation("commitment", t_now, "committed_until moved backwards"))
        if t_new > t_now:
            kept = np.concatenate([np.arange(t_now, t_new, sample_dt), [t_new]])
            gap = np.abs(trajectory.position_at(kept) - previous.trajectory.position_at(kept)).max(axis=1)
            if gap.max() > 1e-5:
                i = int(np.argmax(gap))
                out.append(Violation("commitment", float(kept[i]), f"leaves the committed part by {gap[i]:.4f} m"))

    t_end = _horizon(request, plan, config)
    if until is not None:
        t_end = min(t_end, until)
    out += check_samples(request, trajectory, plan.committed_until, config, t_now, t_end, t_new,
                         check_humans=check_humans, check_priority=check_priority, sample_dt=sample_dt,
                         clearance_m=clearance)
    return out


def _horizon(request: PlanRequest, plan: Plan, config: PlannerConfig) -> float:
    ends = [plan.trajectory.end_time, plan.committed_until, request.t_now + config.human_horizon_s]
    ends += [p.trajectory.end_time for p in request.peers]
    return max(ends) + 1.0


def check_samples(
    request: PlanRequest,
    trajectory,
    committed_until: float,
    config: PlannerConfig,
    t_from: float,
    t_to: float,
    t_new: float,
    *,
    check_humans: bool = True,
    check_priority: bool = True,
    sample_dt: float = 0.01,
    clearance_m: float = 0.0,
) -> list[Violation]:
    """The time-pointwise part of :func:`check_plan` on ``[t_from, t_to]``.

    ``t_new``: where the newly committed piece starts (earlier samples are the
    kept commitment, checked when it was made). Pads for the floor rule are the
    trajectory's first and last xy.
    """
    h = request.teb_m + request.body_radius_m
    times = np.unique(np.concatenate([np.arange(t_from, t_to, sample_dt), [t_to],
                                      trajectory.times[(trajectory.times >= t_from) & (trajectory.times <= t_to)]]))
    p = trajectory.position_at(times)
    own_margin = float(request.speed_mps) * sample_dt / 2.0
    out = _arena_violations(config, trajectory, times, p, h + own_margin)
    out += _static_violations(config, times, p, h + clearance_m + own_margin)
    new_piece = (times >= t_new - 1e-9) & (times <= committed_until + 1e-9)
    remainder = times > committed_until - 1e-9
    for peer in request.peers:
        out += _peer_violations(request, peer, config, times, p, new_piece, remainder, check_priority=check_priority,
                                sample_dt=sample_dt, clearance_m=clearance_m)
    if check_humans and request.risk is not None:
        out += _human_violations(request, config, times, p, t_new)
    return out


def _arena_violations(config: PlannerConfig, trajectory, times: np.ndarray, p: np.ndarray,
                      grown: np.ndarray) -> list[Violation]:
    """The own box (half-widths ``grown``) in the arena; on the floor only vertically over a pad (first, last xy)."""
    out: list[Violation] = []
    v = trajectory.velocity_at(times)
    lo = np.asarray(config.arena_min, dtype=np.float64)
    hi = np.asarray(config.arena_max, dtype=np.float64)
    bad_xy = np.any((p[:, :2] - grown[:2] < lo[:2] - 1e-9) | (p[:, :2] + grown[:2] > hi[:2] + 1e-9), axis=1)
    bad_top = p[:, 2] + grown[2] > hi[2] + 1e-9
    low = p[:, 2] - grown[2] < lo[2] - 1e-9
    pads = [trajectory.positions[0, :2], trajectory.positions[-1, :2]]
    on_pad = np.zeros(times.shape[0], dtype=bool)
    for pad in pads:
        on_pad |= np.abs(p[:, :2] - pad).max(axis=1) < 1e-5  # absolute-time rounding moves points ~1e-7 m
    vertical = np.abs(v[:, :2]).max(axis=1) < 1e-5
    bad_floor = low & ~(on_pad & vertical)
    for kind, mask in (("arena", bad_xy | bad_top), ("floor", bad_floor)):
        if mask.any():
            i = int(np.argmax(mask))
            out.append(Violation(kind, float(times[i]), f"box at {p[i]} leaves the arena"))
    return out


def _static_violations(config: PlannerConfig, times: np.ndarray, p: np.ndarray,
                       own_static: np.ndarray) -> list[Violation]:
    """The own box (half-widths ``own_static``) off every static obstacle."""
    out: list[Violation] = []
    for box in config.obstacle_array:
        hit = _overlap(p, own_static, box[0], box[1], np.zeros(3))
        if hit.any():
            i = int(np.argmax(hit))
            out.append(Violation("static", float(times[i]), f"box at {p[i]} enters obstacle {box.tolist()}"))
    return out


def _peer_violations(request: PlanRequest, peer: PeerPlan, config: PlannerConfig, times: np.ndarray, p: np.ndarray,
                     new_piece: np.ndarray, remainder: np.ndarray, *, check_priority: bool, sample_dt: float,
                     clearance_m: float) -> list[Violation]:
    """One peer: off its possible positions on the new piece (and after, once it is gone), off its tube after."""
    out: list[Violation] = []
    t_now = float(request.t_now)
    eps = config.clock_skew_bound_s
    v_j = _peer_speed(peer)
    other = peer.teb_m + peer.body_radius_m + clearance_m
    rel_margin = (float(request.speed_mps) + 2.0 * v_j) * sample_dt / 2.0
    own = request.teb_m + request.body_radius_m + rel_margin
    c_j = max(peer.committed_until, peer.trajectory.times[0])
    if config.peers_may_stop:
        box_lo, box_hi = _committed_box(peer, sample_dt)
        growth = v_j * np.maximum(0.0, times + eps - c_j)
        centre_lo, centre_hi = box_lo[None, :], box_hi[None, :]
    else:
        growth = v_j * (eps + np.maximum(0.0, times - c_j))
        centre_lo = centre_hi = peer.trajectory.position_at(np.minimum(times, c_j))
    if peer.max_growth_s is not None:
        growth = np.minimum(growth, v_j * (peer.max_growth_s + (0.0 if config.peers_may_stop else eps)))
    x_lo = centre_lo - growth[:, None]
    x_hi = centre_hi + growth[:, None]
    gone = (not peer.alive) or (t_now - peer.made_at + eps) > config.peer_timeout_s
    possible_hit = _overlap(p, own, x_lo, x_hi, other)
    mask = possible_hit & (new_piece | (remainder & gone))
    if mask.any():
        i = int(np.argmax(mask))
        kind = "peer_gone" if gone and not new_piece[i] else "peer_commit"
        out.append(Violation(kind, float(times[i]), f"inside {peer.robot_id}'s possible positions"))
    if check_priority and not gone and peer.priority <= request.priority:
        age = max(t_now - peer.made_at + eps, 0.0)
        center = peer.trajectory.position_at(times)
        tube_hit = _overlap(p, own, center - v_j * age, center + v_j * age, other) & remainder
        if tube_hit.any():
            i = int(np.argmax(tube_hit))
            out.append(Violation("peer_tube", float(times[i]), f"inside {peer.robot_id}'s tube (age {age:.3f} s)"))
    return out


def _human_violations(request: PlanRequest, config: PlannerConfig, times: np.ndarray, p: np.ndarray,
                      t_new: float) -> list[Violation]:
    """The predicted human risk in the footprint <= P_th at every sample of the new piece inside the window."""
    assert request.risk is not None
    h = request.teb_m + request.body_radius_m
    t_now = float(request.t_now)
    window_end = request.human_window_end if request.human_window_end is not None else t_now + config.human_horizon_s
    inside = (times >= t_new - 1e-9) & (times <= window_end) & (p[:, 2] - h[2] < config.human_height_m)
    if not inside.any():
        return []
    footprint = h[:2] + config.human_radius_m
    risk = np.asarray(request.risk(p[inside, :2], times[inside], footprint), dtype=np.float64)
    risk = np.where(np.isfinite(risk), risk, 1.0)
    over = risk > config.p_th + 1e-12
    if not over.any():
        return []
    i = int(np.argmax(over))
    return [Violation("human", float(times[inside][i]), f"risk {risk[i]:.4f} > P_th {config.p_th}")]
