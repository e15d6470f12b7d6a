"""What a peer's plan tells us about where it can be (docs/design.md section 4, docs/safety.md).

Peer j published plan m (trajectory ``p_m`` from its first time ``t0``,
committed until ``c``), we hold it at our time ``s``; ``eps`` is the clock-skew
bound and ``v`` the per-axis speed bound of its reference.

Possible positions (rule 2). Until ``c`` the robot flies ``p_m`` exactly (on
its own clock, which is within ``eps`` of ours); afterwards its reference
moves at most ``v`` per axis. So at our time ``tau`` its reference lies in

    X_j(tau) = p_m(min(tau, c)) (+) box(v * (eps + max(0, tau - c))).

With ``PlannerConfig.peers_may_stop`` (rule 6's stop-anywhere option, for robot
processes that may freeze their reference on the committed piece) it is the
whole committed trace's box instead,

    X_j(tau) = bbox(p_m([t0, c])) (+) box(v * max(0, tau + eps - c)).

Either holds whatever the message delay; it is what every newly committed
piece must avoid, for peers of every priority.

STP tube (rule 4). For the uncommitted remainder, higher-priority plans are
followed as published, inflated for their age ``a = s - made_at + eps``:

    T_j(tau) = p_m(tau) (+) box(v * a).

Gone peers (liveliness lost, or plan older than the peer timeout) are
``X_j`` for every ``tau`` and every priority: an obstacle whose reachable set
keeps growing from its last commitment (up to ``max_growth_s`` when given).

Both sets are boxes of the peer's reference; the obstacle adds both robots'
TEBs and body radii (and the clearance) as ``half_width``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from scaffold_agents.robot.planner.problem import PeerPlan, PlannerConfig

Kind = Literal["commit", "tube", "gone"]


@dataclass(frozen=True, eq=False)
class MovingBox:
    """A box of reference positions ``[lo(t), hi(t)]``, piecewise linear between ``times``.

    Constant before the first and after the last breakpoint; an obstacle only
    on ``[valid_from, valid_until]``. ``half_width`` is added on every side.
    """

    times: np.ndarray  # (n,) absolute
    lo: np.ndarray  # (n, 3)
    hi: np.ndarray  # (n, 3)
    valid_from: float
    valid_until: float
    half_width: np.ndarray  # (3,)
    robot_id: str
    kind: Kind

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Corners at times t (M,): lo (M, 3), hi (M, 3)."""
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        lo = np.stack([np.interp(t, self.times, self.lo[:, a]) for a in range(3)], axis=-1)
        hi = np.stack([np.interp(t, self.times, self.hi[:, a]) for a in range(3)], axis=-1)
        return lo, hi


def reference_speed(peer: PeerPlan) -> float:
    """The per-axis speed bound to assume: the stated one, or the plan's own fastest segment if larger."""
    return max(float(peer.speed_mps), peer.trajectory.max_axis_speed())


def validate_peer(peer: PeerPlan) -> None:
    """Raise ValueError for a plan no reasoning can use."""
    numbers = [peer.body_radius_m, peer.speed_mps, peer.made_at, peer.committed_until]
    if not (np.isfinite(numbers).all() and np.isfinite(peer.teb_m).all()):
        raise ValueError(f"peer {peer.robot_id}: non-finite numbers")
    if peer.body_radius_m < 0 or (peer.teb_m < 0).any() or peer.speed_mps <= 0:
        raise ValueError(f"peer {peer.robot_id}: negative size or non-positive speed")
    if peer.max_growth_s is not None and not (np.isfinite(peer.max_growth_s) and peer.max_growth_s >= 0):
        raise ValueError(f"peer {peer.robot_id}: max_growth_s must be finite and >= 0")


def committed_trace_box(peer: PeerPlan) -> tuple[np.ndarray, np.ndarray]:
    """Bounding box of the committed trace p_m([t0, c])."""
    trajectory = peer.trajectory
    t0 = trajectory.start_time
    c = max(float(peer.committed_until), t0)
    piece = trajectory.between(t0, c)
    return piece.positions.min(axis=0), piece.positions.max(axis=0)


def possible_positions(
    peer: PeerPlan, skew: float, grow_until: float, may_stop: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """X_j as breakpoints (times, lo, hi) in our clock; growth is linear up to its cap or ``grow_until``.

    Exact promise (default): on its committed piece the peer is at ``p_m`` give or
    take ``v eps`` of clock skew, ``X_j(tau) = p_m(min(tau, c)) (+) box(v (eps + (tau - c)^+))``.
    ``may_stop``: the whole committed trace's box instead (rule 6's stop-anywhere).
    """
    trajectory = peer.trajectory
    v = reference_speed(peer)
    t0 = trajectory.start_time
    c = max(float(peer.committed_until), t0)
    end = c + peer.max_growth_s if peer.max_growth_s is not None else max(grow_until, c)
    if may_stop:
        lo, hi = committed_trace_box(peer)
        start = c - skew
        end -= skew
        if end <= start:
            return np.array([start]), lo[None, :], hi[None, :]
        grown = v * (end - start)
        return np.array([start, end]), np.stack([lo, lo - grown]), np.stack([hi, hi + grown])
    piece = trajectory.between(t0, c)
    times, centre = piece.times, piece.positions
    margin = np.full(times.shape[0], v * skew)
    if end > c:
        times = np.append(times, end)
        centre = np.vstack([centre, centre[-1]])
        margin = np.append(margin, v * (skew + end - c))
    return times, centre - margin[:, None], centre + margin[:, None]


def stp_tube(peer: PeerPlan, age_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """T_j as breakpoints (times, lo, hi): the plan inflated by v * age."""
    inflate = reference_speed(peer) * max(age_s, 0.0)
    positions = peer.trajectory.positions
    return peer.trajectory.times.copy(), positions - inflate, positions + inflate


def peer_obstacles(
    peer: PeerPlan,
    own_priority: int,
    own_half_width: np.ndarray,
    config: PlannerConfig,
    t_now: float,
    commit_end: float,
    grow_until: float,
) -> list[MovingBox]:
    """The moving obstacles one peer is for this cycle.

    ``commit_end`` is the end of the piece this cycle commits (t_now + H_c):
    before it every peer is X_j; after it a fresh higher-priority peer is its
    STP tube, a fresh lower-priority one is nothing, a gone one stays X_j.
    """
    validate_peer(peer)
    half_width = np.asarray(own_half_width, dtype=np.float64) + peer.teb_m + peer.body_radius_m + config.clearance_m
    gone = peer.is_gone(t_now, config)
    if not config.age_inflation and not gone:
        # The delay study's ablation: the published plan, as if it had just arrived.
        times, exact = peer.trajectory.times, peer.trajectory.positions
        boxes = [MovingBox(times, exact, exact, -np.inf, commit_end, half_width, peer.robot_id, "commit")]
        if peer.priority <= own_priority:
            boxes.append(MovingBox(times, exact, exact, commit_end, np.inf, half_width, peer.robot_id, "tube"))
        return boxes
    times, lo, hi = possible_positions(peer, config.clock_skew_bound_s, grow_until, config.peers_may_stop)
    boxes = [
        MovingBox(
            times,
            lo,
            hi,
            -np.inf,
            np.inf if gone else commit_end,
            half_width,
            peer.robot_id,
            "gone" if gone else "commit",
        )
    ]
    # Equal priority should not happen (the fleet file forbids it); treat it as higher, the safe side.
    if not gone and peer.priority <= own_priority:
        times, lo, hi = stp_tube(peer, peer.age_s(t_now, config.clock_skew_bound_s))
        boxes.append(MovingBox(times, lo, hi, commit_end, np.inf, half_width, peer.robot_id, "tube"))
    return boxes
