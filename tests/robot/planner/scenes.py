"""Scenes for the planner tests: small arenas, peers with plans, and humans with real risk.

The test humans are a real probabilistic model, not a mock of the predictor:
human i walks a straight line ``c_i(t) = c_i0 + u_i (t - t_i0)`` (|u_i| <= v_h)
and its true position is ``c_i(t) + xi`` with ``xi ~ N(0, sigma_i^2 I)`` fixed
over time, present with probability ``w_i``. The probability that its centre
is in a box is a product of two erf differences; humans combine by noisy-OR,
like the predictor's. Because the noise is a fixed offset, a box grown by
``v_h |t - t'|`` at ``t'`` contains every outcome of the box at ``t``: the
same time-dilation property the real predictor guarantees between its steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import erf

from scaffold_agents.robot.planner.problem import PeerPlan, Plan, PlannerConfig, PlanRequest
from scaffold_agents.robot.planner.trajectory import Trajectory

T0 = 1_700_000_000.0  # a realistic absolute time: Unix seconds
TEB = np.array([0.2, 0.2, 0.2])
RADIUS = 0.1


@dataclass(frozen=True)
class Walker:
    start: tuple[float, float]
    velocity: tuple[float, float]
    t0: float
    sigma: float = 0.3
    weight: float = 1.0

    def centre(self, t: np.ndarray) -> np.ndarray:
        return np.asarray(self.start) + np.asarray(self.velocity) * (np.asarray(t)[..., None] - self.t0)


class WalkerRisk:
    """risk(xy (N, 2), t (N,), half_width (2,) or (N, 2)) for a set of walkers."""

    def __init__(self, walkers: list[Walker]) -> None:
        self.walkers = list(walkers)
        self.calls = 0

    def per_human(self, xy, t, half_width) -> np.ndarray:
        """(H, N): each walker's probability of being in the box."""
        self.calls += 1
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        hw = np.broadcast_to(np.asarray(half_width, dtype=np.float64), xy.shape)
        out = np.zeros((len(self.walkers), xy.shape[0]))
        for i, w in enumerate(self.walkers):
            c = w.centre(t)
            scale = w.sigma * np.sqrt(2.0)
            out[i] = w.weight * np.prod(0.5 * (erf((xy + hw - c) / scale) - erf((xy - hw - c) / scale)), axis=-1)
        return out

    def __call__(self, xy, t, half_width) -> np.ndarray:
        return 1.0 - np.prod(1.0 - self.per_human(xy, t, half_width), axis=0)


class SteppedRisk:
    """A grid predictor's time behaviour on top of walkers: what ``human_pred.risk`` does.

    Each walker is known only at its own steps ``t0_i + k dt``; at a step instant
    the answer is that step's value, in between the larger of the two neighbouring
    steps with the box grown by how far the walker can get (``v_h |t - t_k|``).
    A valid upper bound on the walkers' true probability, but not continuous in
    time: it dips at every step instant, and the steps of different walkers are
    out of phase.
    """

    def __init__(self, walkers: list[Walker], dt: float = 0.1, reach: float = 1.5, phases: list[float] | None = None):
        self.walkers = list(walkers)
        self.dt, self.reach = dt, reach
        self.phases = list(phases) if phases is not None else [0.037 * i for i in range(len(walkers))]

    def per_human(self, xy, t, half_width) -> np.ndarray:
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        hw = np.broadcast_to(np.asarray(half_width, dtype=np.float64), xy.shape)
        out = np.zeros((len(self.walkers), xy.shape[0]))
        for i, (w, phase) in enumerate(zip(self.walkers, self.phases)):
            single = WalkerRisk([w])
            u = (t - (w.t0 + phase)) / self.dt
            k = np.floor(u)
            on_step = np.abs(u - np.round(u)) < 1e-6
            t_lo = w.t0 + phase + k * self.dt
            t_hi = t_lo + self.dt
            lo = single.per_human(xy, t_lo, hw + self.reach * (t - t_lo)[:, None])[0]
            hi = single.per_human(xy, t_hi, hw + self.reach * (t_hi - t)[:, None])[0]
            at = single.per_human(xy, w.t0 + phase + np.round(u) * self.dt, hw)[0]
            out[i] = np.where(on_step, at, np.maximum(lo, hi))
        return out

    def __call__(self, xy, t, half_width) -> np.ndarray:
        return 1.0 - np.prod(1.0 - self.per_human(xy, t, half_width), axis=0)


def config(
    size: tuple[float, float, float] = (8.0, 6.0, 3.0),
    obstacles: tuple = (),
    **overrides,
) -> PlannerConfig:
    values = dict(arena_min=(0.0, 0.0, 0.0), arena_max=size, obstacles=tuple(obstacles), resolution_m=0.5)
    values.update(overrides)
    return PlannerConfig(**values)


def peer(
    robot_id: str,
    priority: int,
    times: list[float],
    points: list[tuple[float, float, float]],
    *,
    made_at: float | None = None,
    commit_s: float = 0.6,
    speed: float = 0.4,
    teb: np.ndarray = TEB,
    radius: float = RADIUS,
    alive: bool = True,
    max_growth_s: float | None = None,
) -> PeerPlan:
    trajectory = Trajectory.from_waypoints(np.asarray(times, dtype=np.float64), np.asarray(points, dtype=np.float64))
    made = trajectory.start_time if made_at is None else made_at
    return PeerPlan(robot_id, priority, trajectory, teb, radius, speed, made, made + commit_s, alive, max_growth_s)


def request(
    t_now: float,
    start: tuple[float, float, float],
    goal: tuple[float, float, float],
    *,
    priority: int = 5,
    speed: float = 0.4,
    teb: np.ndarray = TEB,
    radius: float = RADIUS,
    peers: tuple[PeerPlan, ...] = (),
    risk=None,
    previous: Plan | None = None,
    per_human=None,
) -> PlanRequest:
    return PlanRequest(
        t_now,
        np.asarray(start, dtype=np.float64),
        np.asarray(goal, dtype=np.float64),
        speed,
        teb,
        radius,
        priority,
        peers=tuple(peers),
        risk=risk,
        risk_per_human=per_human,
        previous=previous,
    )


def as_peer(robot_id: str, priority: int, plan: Plan, speed: float = 0.4, teb=TEB, radius=RADIUS) -> PeerPlan:
    """What another robot receives when this plan is published."""
    return PeerPlan(robot_id, priority, plan.trajectory, teb, radius, speed, plan.made_at, plan.committed_until)


def box_gap(a: np.ndarray, half_a: np.ndarray, b: np.ndarray, half_b: np.ndarray) -> np.ndarray:
    """Per sample, the largest per-axis separation between two boxes (> 0: apart, <= 0: overlap)."""
    return (np.abs(a - b) - (half_a + half_b)).max(axis=-1)
