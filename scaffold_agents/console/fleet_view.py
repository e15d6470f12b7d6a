"""What an operator can know of a running fleet: the latest pose, plan and status of every body.

Fed by the transport's subscriptions (decoding and validation stay in runtime/wire.py; only valid
messages reach :meth:`FleetView.on_message`) or by a log's records replayed in order (the recorder's
Foxglove scene). :meth:`FleetView.snapshot` gives one consistent picture that the web page, the
Foxglove scene and the report's animation all draw from, so the three cannot disagree.

Per-robot human predictions are not on the wire (each robot keeps its occupancy grid to itself):
a person is drawn at its mocap pose, with the region a walker at the model's speed could reach
within the prediction horizon, and the model confidence (beta) that each robot's status reports.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import Fleet
from scaffold_agents.runtime.transport import Received, Transport

# 20 Hz: a robot at 0.4 m/s moves 2 cm between two poses taken, against the 0.2 m a view may be off.
POSE_INTERVAL_S = 0.05


@dataclass(frozen=True)
class RobotView:
    """One robot as the fleet sees it: its mocap pose, its last plan split at the commitment, its status."""

    id: str
    position: tuple[float, float, float] | None  # mocap; None before the first pose
    pose_t: float | None
    committed: np.ndarray  # (K, 3) plan points on [made_at, committed_until]
    rest: np.ndarray  # (M, 3) plan points after committed_until
    teb_m: tuple[float, float, float] | None
    plan_state: str | None
    plan_age_s: float | None
    plan_seq: int | None
    goal: tuple[float, float, float] | None
    status: wire.Status | None
    alive: bool | None  # liveliness token; None: not seen either way


@dataclass(frozen=True)
class HumanView:
    id: str
    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    pose_t: float
    reach_m: float  # how far a walker at the model's speed gets within the prediction horizon
    beta: dict[str, float]  # robot id -> that robot's model confidence in this person


@dataclass(frozen=True)
class Snapshot:
    t: float
    robots: list[RobotView]
    humans: list[HumanView]


class PlanLike(Protocol):
    """A plan on the wire (wire.Plan) or as the report loads it (record/run_data.PlanRecord)."""

    @property
    def times(self) -> np.ndarray: ...

    @property
    def positions(self) -> np.ndarray: ...

    @property
    def committed_until(self) -> float: ...


def _at(plan: PlanLike, t: float) -> np.ndarray:
    """The plan's position at ``t``, linear between its points (held at its ends)."""
    return np.array([np.interp(t, plan.times, plan.positions[:, axis]) for axis in range(3)])


def split_plan(plan: PlanLike, now: float) -> tuple[np.ndarray, np.ndarray]:
    """The plan from ``now`` on, cut at ``committed_until``: the piece the robot promised, and the rest.

    Both ends of the committed piece are interpolated, so that a commitment shorter than the plan's
    step still shows (as two points), and the rest starts where it ends.
    """
    start = min(max(now, float(plan.times[0])), float(plan.times[-1]))
    cut = min(max(plan.committed_until, start), float(plan.times[-1]))
    times = plan.times
    inside = plan.positions[(times > start) & (times < cut)]
    after = plan.positions[times > cut]
    committed = np.vstack([_at(plan, start), inside, _at(plan, cut)]) if cut > start else np.zeros((0, 3))
    return committed, np.vstack([_at(plan, cut), after])


@dataclass
class _Latest:
    poses: dict[str, wire.Pose] = field(default_factory=dict)
    plans: dict[str, wire.Plan] = field(default_factory=dict)
    statuses: dict[str, wire.Status] = field(default_factory=dict)
    alive: dict[str, bool] = field(default_factory=dict)
    updates: int = 0


class FleetView:
    """The latest of every body; thread-safe (zenoh calls back on its own threads)."""

    def __init__(self, fleet: Fleet) -> None:
        self.fleet = fleet
        self.robot_ids = [r.id for r in fleet.robots]
        self.human_ids = [h.id for h in fleet.humans]
        self._latest = _Latest()
        self._lock = threading.Lock()
        self._reach_m = fleet.prediction.human_speed_mps * fleet.prediction.horizon_s

    @property
    def updates(self) -> int:
        with self._lock:
            return self._latest.updates

    def on_message(self, message: object) -> None:
        """Take one valid message (any other kind is ignored: commands, truth, bridge status)."""
        with self._lock:
            latest = self._latest
            if isinstance(message, wire.Pose):
                latest.poses[message.body] = message
            elif isinstance(message, wire.Plan):
                latest.plans[message.robot_id] = message
            elif isinstance(message, wire.Status):
                latest.statuses[message.robot_id] = message
            else:
                return
            latest.updates += 1

    def on_received(self, received: Received) -> None:
        self.on_message(received.message)

    def on_liveliness(self, key: str, alive: bool) -> None:
        parsed = keys.parse(key)
        if parsed.kind == "alive":
            with self._lock:
                self._latest.alive[parsed.name] = alive

    def subscribe(self, transport: Transport, pose_interval_s: float = POSE_INTERVAL_S) -> None:
        """Subscribe to what an operator may read: mocap, plans, statuses, the robots' liveliness.

        Poses are taken at most every ``pose_interval_s`` per body (the rest skipped undecoded):
        a view refreshed at 10 Hz needs no 100 Hz stream, and decoding it is most of a viewer's CPU.
        """
        name = self.fleet.name
        transport.subscribe(keys.mocap_all(name), self.on_received, expected=wire.Pose, min_interval_s=pose_interval_s)
        transport.subscribe(keys.plans_all(name), self.on_received, expected=wire.Plan)
        transport.subscribe(keys.statuses_all(name), self.on_received, expected=wire.Status)
        transport.watch_liveliness(keys.alive_all(name), self.on_liveliness)

    def snapshot(self, now: float) -> Snapshot:
        with self._lock:
            poses = dict(self._latest.poses)
            plans = dict(self._latest.plans)
            statuses = dict(self._latest.statuses)
            alive = dict(self._latest.alive)
        robots = [self._robot(rid, poses.get(rid), plans.get(rid), statuses.get(rid), alive.get(rid), now)
                  for rid in self.robot_ids]
        humans = [self._human(poses[hid], statuses) for hid in self.human_ids if hid in poses]
        return Snapshot(now, robots, humans)

    @staticmethod
    def _robot(rid: str, pose: wire.Pose | None, plan: wire.Plan | None, status: wire.Status | None,
               alive: bool | None, now: float) -> RobotView:
        empty = np.zeros((0, 3))
        committed, rest = split_plan(plan, now) if plan is not None else (empty, empty)
        position = pose.position if pose is not None else (status.position if status is not None else None)
        return RobotView(
            id=rid, position=position, pose_t=pose.t if pose is not None else None,
            committed=committed, rest=rest, teb_m=plan.teb_m if plan is not None else None,
            plan_state=plan.state if plan is not None else None,
            plan_age_s=max(0.0, now - plan.made_at) if plan is not None else None,
            plan_seq=plan.seq if plan is not None else None,
            goal=status.goal if status is not None else (plan.goal if plan is not None else None),
            status=status, alive=alive)

    def _human(self, pose: wire.Pose, statuses: dict[str, wire.Status]) -> HumanView:
        beta = {rid: s.human_beta[pose.body] for rid, s in statuses.items() if pose.body in s.human_beta}
        return HumanView(pose.body, pose.position, pose.velocity, pose.t, self._reach_m, beta)
