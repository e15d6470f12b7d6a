"""What goes into one planning cycle and what comes out: small frozen dataclasses.

Units are SI; times are absolute Unix seconds on the planning robot's clock
except inside a :class:`PeerPlan`, whose times are the sender's clock (the
clock-skew bound covers the difference). Nothing here reads a clock.

Priorities follow the fleet file: a *smaller* number is a *higher* priority
(robot 0 plans first and ignores everyone's uncommitted remainder). A robot
boxed in by higher-priority tubes may declare itself *urgent*: it then ranks
above every robot that is not (:func:`rank`; docs/safety.md, rule 4).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Literal

import numpy as np

from scaffold_agents.robot.planner.outcome import PlanOutcome, reason_text
from scaffold_agents.robot.planner.trajectory import Trajectory

# risk(xy (N, 2), t (N,), half_width (2,) or (N, 2)) -> (N,) probability that some human's
# centre lies in the box [x - hw_x, x + hw_x] x [y - hw_y, y + hw_y] at time t.
RiskFn = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


# Larger than any fleet's priorities: an urgent robot's rank is below (ahead of) all of them.
URGENT_RANK_SHIFT = 1 << 32


def rank(priority: int, urgent: bool) -> int:
    """The number plans are ordered by: the fleet's priority, moved ahead of every non-urgent robot when urgent.

    Two urgent robots keep the fleet's order between them, so the order stays total.
    """
    return int(priority) - URGENT_RANK_SHIFT if urgent else int(priority)


def _vec3(value) -> np.ndarray:
    array = np.array(value, dtype=np.float64).reshape(3)
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
class PlannerConfig:
    """The fleet-wide settings the planner needs, as plain numbers.

    ``obstacles`` is a tuple of ``(min_xyz, max_xyz)`` boxes. Build it from a
    fleet file with ``scaffold_agents.robot.block_settings.planner_config_from_fleet``;
    the defaults match the fleet file's.
    """

    arena_min: tuple[float, float, float]
    arena_max: tuple[float, float, float]
    obstacles: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...] = ()
    # planner
    resolution_m: float = 0.5
    flight_height_m: float = 1.0
    z_levels: int = 1
    max_plan_duration_s: float = 180.0
    goal_tolerance_m: float = 0.15
    # safety
    p_th: float = 0.05
    human_height_m: float = 2.0
    clock_skew_bound_s: float = 0.0
    delay_bound_s: float = 0.4
    # timing
    planning_rate_hz: float = 10.0
    commit_horizon_s: float = 0.6
    peer_timeout_s: float = 1.5
    # humans, as the predictor sees them
    human_radius_m: float = 0.25
    human_speed_mps: float = 1.4  # the fastest a human moves between two risk samples
    human_horizon_s: float = 2.0  # human risk is a hard constraint on [t_now, t_now + this]
    # Risk slices along a segment at most this long (two probes each; at most the predictor's step).
    human_check_step_s: float = 0.05
    # Extra clearance on top of TEBs and body radii against static obstacles and peers (m):
    # it absorbs rounding and lets the sampled checker agree with the exact search.
    clearance_m: float = 0.02
    # Past the prediction window humans are held at their last predicted distribution, grown by
    # this much (m): a liveness heuristic that keeps the rest of a plan out of their way, so a
    # 0.4 m/s robot is not caught by a walker it could have seen coming (tighter, then none, if
    # that closes the way to the goal).
    human_hold_margin_m: float = 0.5
    # Rule 6's stop-anywhere: robots may freeze their reference anywhere on their committed
    # piece, so peers keep clear of the whole committed trace (more cautious, fewer deadlock-free
    # encounters). Off: a committed piece is flown exactly as published.
    peers_may_stop: bool = False
    # Ablation switch for the delay study only (``scaffold bench delay``); never off in a fleet.
    # Off: a peer's plan is taken as fresh whatever its age: the peer is assumed to fly exactly
    # what it published (no growth past its commitment, STP tubes not inflated by age).
    age_inflation: bool = True

    def __post_init__(self) -> None:
        lo, hi = np.asarray(self.arena_min, float), np.asarray(self.arena_max, float)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(hi > lo):
            raise ValueError("arena_min must be below arena_max on every axis")
        if not (0.05 < self.resolution_m <= 2.0):
            raise ValueError("resolution_m must be in (0.05, 2]")
        if self.z_levels < 1:
            raise ValueError("z_levels must be >= 1")
        if self.commit_horizon_s <= 0 or self.max_plan_duration_s <= 0:
            raise ValueError("commit_horizon_s and max_plan_duration_s must be positive")

    @property
    def obstacle_array(self) -> np.ndarray:
        """(B, 2, 3) float64: [b, 0] = min corner, [b, 1] = max corner."""
        return np.array(self.obstacles, dtype=np.float64).reshape(-1, 2, 3)


@dataclass(frozen=True, eq=False)
class PeerPlan:
    """Another robot's latest plan as this robot received it.

    ``made_at`` and ``committed_until`` are the sender's clock. ``speed_mps`` is
    the per-axis bound its reference obeys (the planner also takes the plan's
    own fastest segment, whichever is larger). ``alive`` is its liveliness
    token. ``max_growth_s`` bounds how long its reachable set keeps growing
    past its commitment once it is gone (e.g. the time a dead drone's watchdog
    takes to cut its motors); ``None`` grows it for as long as a plan lasts.
    """

    robot_id: str
    priority: int
    trajectory: Trajectory
    teb_m: np.ndarray
    body_radius_m: float
    speed_mps: float
    made_at: float
    committed_until: float
    alive: bool = True
    max_growth_s: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "teb_m", _vec3(self.teb_m))

    def age_s(self, t_now: float, clock_skew_bound_s: float) -> float:
        """docs/design.md section 4: now minus the time it was made, plus the skew bound."""
        return float(t_now - self.made_at + clock_skew_bound_s)

    def is_gone(self, t_now: float, config: PlannerConfig) -> bool:
        """Liveliness lost, or its latest plan older than the peer timeout."""
        return (not self.alive) or self.age_s(t_now, config.clock_skew_bound_s) > config.peer_timeout_s


@dataclass(frozen=True, eq=False)
class Plan:
    """A published plan: the trajectory, when it was made, and how far it is a promise.

    ``node_time`` / ``node_dt``: the search grid's clock (the trajectory sits on
    a lattice node at ``node_time + k * node_dt``), so the next cycle can splice
    without falling off the grid's rhythm.
    """

    trajectory: Trajectory
    made_at: float
    committed_until: float
    node_time: float | None = None
    node_dt: float | None = None


@dataclass(frozen=True, eq=False)
class PlanRequest:
    """One planning cycle's question.

    ``position``: the robot's reference at ``t_now`` when there is no previous
    plan (on the pad before take-off). With a previous plan the reference *is*
    that plan, and the new plan starts from it. ``velocity`` is recorded but
    not used: the planner's model is a point with a per-axis speed bound and
    no acceleration limit (FaSTrack's TEB covers the mismatch), so a plan may
    set off at full speed from any state.
    """

    t_now: float
    position: np.ndarray
    goal: np.ndarray
    speed_mps: float  # per-axis planner speed limit v_p
    teb_m: np.ndarray  # (3,) tracking error bound half-widths
    body_radius_m: float
    priority: int
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    peers: tuple[PeerPlan, ...] = ()
    risk: RiskFn | None = None
    # The same query per human, (N,) -> (H, N) (e.g. CollisionRisk.per_human): a tighter dense bound.
    risk_per_human: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray] | None = None
    previous: Plan | None = None
    # Absolute time up to which human risk is a hard constraint (default t_now + human_horizon_s).
    human_window_end: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", np.array(self.position, dtype=np.float64).reshape(-1))
        object.__setattr__(self, "goal", np.array(self.goal, dtype=np.float64).reshape(-1))
        object.__setattr__(self, "velocity", np.array(self.velocity, dtype=np.float64).reshape(-1))
        object.__setattr__(self, "teb_m", np.array(self.teb_m, dtype=np.float64).reshape(-1))
        object.__setattr__(self, "peers", tuple(self.peers))

    @property
    def half_width(self) -> np.ndarray:
        """Own box half-widths: TEB plus body radius."""
        return self.teb_m + self.body_radius_m


Status = Literal["ok", "escape", "failed"]


@dataclass(frozen=True)
class PlanStats:
    """Where one cycle's time went (milliseconds) and what the search did."""

    total_ms: float = 0.0
    map_ms: float = 0.0
    risk_ms: float = 0.0
    search_ms: float = 0.0
    steps: int = 0
    risk_queries: int = 0
    obstacles: int = 0
    committed_max_risk: float = 0.0


@dataclass(frozen=True, eq=False)
class PlanResult:
    """The answer. ``plan`` is always flyable, also when ``status`` is "failed"
    (it is None only for a request with neither a finite position nor a previous plan).

    - "ok": reaches the goal, every constraint holds (human risk <= P_th in the window).
    - "escape": not every constraint can hold, so the least important ones give way
      (``relaxed`` says which): first the priority order ("priority": the plan crosses a
      higher-priority robot's tube inside the prediction window rather than fly into a
      human, or holds where those tubes come only after a while, when no hover is free of
      them for ever; every peer's commitment is still avoided), then human risk ("humans": no
      path keeps risk <= P_th, e.g. a human walked onto the robot; the plan minimises
      exposure ``sum (risk - P_th)^+ dt`` over the window, each person either walking on
      as predicted or standing where they are now). The arena, the
      boxes and every peer's possible positions on the new piece always hold. It may
      stop short of the goal (``reaches_goal``).
    - "failed": no new plan; ``plan`` is the previous plan's committed part and a hover
      at its end (docs/design.md section 4, rule 5), with ``outcome`` saying why.

    ``outcome`` is the kind (compare it, never parse ``reason``); ``detail`` free text.
    """

    status: Status
    plan: Plan | None
    outcome: PlanOutcome
    reaches_goal: bool
    max_risk: float
    exposure: float = 0.0
    stats: PlanStats = PlanStats()
    relaxed: tuple[str, ...] = ()  # what an "escape" gave up: "priority", "humans"
    detail: str = ""

    @property
    def reason(self) -> str:
        """The outcome as logged and published: ``"<kind>"`` or ``"<kind>: <detail>"``."""
        return reason_text(self.outcome, self.detail)

    @property
    def ok(self) -> bool:
        return self.status == "ok"
