"""One planning cycle: predict every human, then plan; plain data in, plain data out.

:class:`PlanningCycle` owns what persists between cycles (one predictor per
human, the planner, the last plan, which the next one must continue) and
nothing else: no clock, no bus, no threads. The robot process runs it in a
worker process of its own so the planner never holds the tracking loop's GIL
(:mod:`scaffold_agents.robot.planning_worker`); the evaluation harness calls it
directly.

Which plan a cycle makes depends on the mission:

- flying (or about to take off): a search from the previous plan to the goal,
  or, when the goal cannot be had now, to a waiting place out of people's way
  or a landing spot next to a pad a person blocks (:mod:`.target` decides,
  :mod:`.planner.fallback` finds the places);
- on the pad (before take-off, after landing): a hover at the pad, a standing
  promise to stay put;
- holding on the onboard estimator (own mocap stale): a hover where we are,
  its tube grown by how far the drone may have drifted;
- e-stopped: a tube from where the drone is down to the floor, where it falls.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np

from scaffold_agents.human_pred.predictor import HumanPredictor, PredictionError, PredictionModel
from scaffold_agents.human_pred.risk import CollisionRisk
from scaffold_agents.robot.planner.fallback import WaitingMap, landing_candidates, landing_spot, near_any, waiting_place
from scaffold_agents.robot.planner.outcome import PlanOutcome
from scaffold_agents.robot.planner.planner import TrajectoryPlanner
from scaffold_agents.robot.planner.problem import PeerPlan, Plan, PlanRequest, PlanResult, rank
from scaffold_agents.robot.planner.trajectory import Trajectory
from scaffold_agents.robot.target import GOAL, LAND_NEAR, WAIT, TargetKeeper, TargetSettings
from scaffold_agents.runtime.wire import Mode, PlanState, vector3

log = logging.getLogger("scaffold.robot.planning")

GROUND_Z_M = 0.05


@dataclass(frozen=True)
class OwnPose:
    t: float
    position: tuple[float, float, float]
    velocity: tuple[float, float, float]


@dataclass(frozen=True)
class PlanningInputs:
    t_now: float
    mode: Mode  # the mission mode
    wants_flight: bool
    goal: tuple[float, float, float]
    pose: OwnPose | None
    pose_age_s: float  # now minus the pose's capture time, plus the clock-skew bound
    observations: dict[str, list[tuple[float, float, float]]]  # human id -> [(t, x, y)] since last cycle
    peers: tuple[PeerPlan, ...] = ()
    # The last plan this robot published: every new plan continues its committed part. It
    # travels with the inputs (rather than living in the cycle) so a restarted worker keeps
    # the promise its predecessor made.
    previous: Plan | None = None


@dataclass(frozen=True)
class PlanningOutputs:
    plan: Plan | None  # None: nothing to publish (no pose yet)
    state: PlanState  # wire.Plan.state
    is_flight: bool  # a plan the tracker flies (else a standing promise)
    teb_m: tuple[float, float, float]
    status: str = "none"  # the planner's: "ok" | "escape" | "failed" | "none" (no search this cycle)
    reason: str = ""
    max_risk: float = 0.0
    plan_ms: float | None = None
    predict_ms: float = 0.0
    human_beta: dict[str, float] = field(default_factory=dict)
    rejected_observations: int = 0
    # What the plan aims at: "goal", "wait" (a waiting place) or "land_near" (a spot next to the pad).
    target_kind: str = GOAL
    target: tuple[float, float, float] | None = None
    # Boxed in by higher-priority tubes: this robot's plans rank above every non-urgent robot's.
    urgent: bool = False


@dataclass
class RobotPlanningSpec:
    """What the cycle needs to know about its own robot (plain numbers).

    ``relevance_radius_m``: humans farther than this from the robot are observed (their
    beliefs stay current) but not predicted this cycle. Within the prediction window
    (where human risk is a hard constraint) a human moves at most ``v_h H`` and the robot
    at most ``sqrt(2) v_p H``, so a human farther than ``(v_h + sqrt(2) v_p) H`` plus both
    footprints cannot put mass where the robot can be (see blocks.relevance_radius_m).
    """

    priority: int
    speed_mps: float
    body_radius_m: float
    commit_horizon_s: float
    relevance_radius_m: float = float("inf")
    # The other robots' pads (start and goal, x y): a landing spot keeps clear of them.
    other_pads: tuple[tuple[float, float], ...] = ()
    target: TargetSettings = TargetSettings()


# (pose age s, blind) -> (3,) TEB half-widths: the tables' bound grown for an old pose, or
# for a drone holding blind on its onboard estimator (see robot/fastrack/latency.py).
BoundFn = Callable[[float, bool], np.ndarray]


class PlanningCycle:
    def __init__(self, spec: RobotPlanningSpec, planner: TrajectoryPlanner, prediction_model: PredictionModel,
                 bound: BoundFn, predictor_factory: Callable[[PredictionModel, str], HumanPredictor] = HumanPredictor,
                 waiting: WaitingMap | None = None) -> None:
        self.spec = spec
        self.waiting = waiting
        self.keeper = TargetKeeper(spec.target)
        self._urgent_since: float | None = None
        self._urgent_again_at = -float("inf")  # urgency that did not help is not raised again before this
        # Another predictor with HumanPredictor's observe/predict (the evaluation's baselines).
        self.predictor_factory = predictor_factory
        self.bound = bound
        self.planner = planner
        self.prediction_model = prediction_model
        self._predictors: dict[str, HumanPredictor] = {}
        self._last_seen: dict[str, tuple[float, float]] = {}

    def run(self, inputs: PlanningInputs) -> PlanningOutputs:
        started = time.perf_counter()
        predictions, rejected = self._predict(inputs)
        predict_ms = (time.perf_counter() - started) * 1e3
        beta = {p.human_id: float(p.expected_beta) for p in predictions}
        common: dict[str, Any] = dict(predict_ms=predict_ms, human_beta=beta, rejected_observations=rejected)
        pose = inputs.pose
        teb = vector3(self.bound(inputs.pose_age_s, inputs.mode == "holding"))
        if pose is None:
            return PlanningOutputs(None, "grounded", False, teb, **common)
        if inputs.mode in ("estopped", "failed"):
            return self._standing_plan(inputs, teb, "estopped" if inputs.mode == "estopped" else "grounded", common)
        if inputs.mode == "holding":
            return self._standing_plan(inputs, teb, "fallback", common)
        if not inputs.wants_flight or (inputs.previous is None and inputs.mode in ("grounded", "landed")):
            # On the pad with no plan yet, promise to stay first (assumption A5): a flight plan
            # made without one starts climbing at t_now, and the first cycle (cold caches) can
            # take most of a second, so the drone would start 0.4 m below its reference.
            return self._standing_plan(inputs, teb, "grounded", common)
        return self._fly(inputs, teb, predictions, common)

    # -- flight: the goal, or a waiting place, or a spot next to the pad -------------------
    def _fly(self, inputs: PlanningInputs, teb: tuple, predictions: list, common: dict) -> PlanningOutputs:
        previous = inputs.previous
        assert inputs.pose is not None  # run() flies only with a pose
        risk = CollisionRisk(predictions) if predictions else None
        goal = np.asarray(inputs.goal, dtype=float)
        if goal[2] <= GROUND_Z_M:
            # A landing where the robot happens to be (its mocap back during a blind descent, an
            # operator's land) may lie nearer a wall than its tube allows: the planner refuses
            # such a goal, and the robot hovered beside it for good (bench faults, mocap_dropout_3s
            # and router_restart). It lands at the nearest spot where the tube fits instead, one
            # TEB further in: the tracker puts it down within its TEB of the spot, and a start
            # nearer the wall than the tube is refused too (it could never take off again).
            # The largest TEB with mocap, not this cycle's (it grows with the pose's age): a goal a
            # few um elsewhere every cycle put every plan's descent one node later, and the robot
            # hung at 0.5 m (bench faults router_restart, 109 s).
            goal = self.planner.into_arena(goal, 2 * np.asarray(self.bound(math.inf, False)) + self.spec.body_radius_m)
        request = PlanRequest(
            t_now=inputs.t_now,
            position=np.asarray(inputs.pose.position),
            velocity=np.asarray(inputs.pose.velocity) if previous is None else np.zeros(3),
            goal=goal,
            speed_mps=self.spec.speed_mps,
            teb_m=np.asarray(teb),
            body_radius_m=self.spec.body_radius_m,
            priority=rank(self.spec.priority, self._urgent_since is not None),
            peers=inputs.peers,
            risk=risk.probability if risk is not None else None,
            risk_per_human=risk.per_human if risk is not None else None,
            previous=previous,
        )
        on_pad = request.goal[2] <= GROUND_Z_M
        pad_blocked = on_pad and bool(self._crowded(request, request.goal[None, :2])[0])
        self.keeper.observe(inputs.t_now, request.position, request.goal, pad_blocked)
        self._release_urgency(inputs.t_now)
        result, kind = self._aim(request)
        target = request.goal if kind == GOAL else self.keeper.point
        return PlanningOutputs(
            result.plan, "fallback" if result.status == "failed" else "nominal", True, teb,
            status=result.status, reason=result.reason, max_risk=float(result.max_risk),
            plan_ms=float(result.stats.total_ms), target_kind=kind,
            target=vector3(target), urgent=self._urgent_since is not None, **common,
        )

    def _aim(self, request: PlanRequest) -> tuple[PlanResult, str]:
        """Plan to the keeper's target; away from the goal, retry the goal now and then."""
        keeper, t = self.keeper, request.t_now
        if keeper.kind == GOAL:
            result = self.planner.plan(request)
            # The pad blocked beyond the fleet's bound and no clean plan onto it: land next to
            # it, whether or not the robot still gains ground (two_rooms seed 0: it crept toward a
            # pad two people stood by for 20 s, and the robot behind it waited on it).
            if keeper.may_land_near(t) and not _clean(result) and self._go_land_near(request):
                return self._to_target(request)
            if keeper.stuck(t):
                urgent = self._become_urgent(request)
                if urgent is not None:
                    return urgent, GOAL
                self._choose_fallback(request)
            return result, GOAL
        if keeper.retry_due(t):
            result = self.planner.plan(request)
            if _clean(result):
                keeper.back_to_goal(t)
                return result, GOAL
            urgent = self._become_urgent(request)
            if urgent is not None:
                return urgent, GOAL
            self._choose_fallback(request)
        return self._to_target(request)

    def _to_target(self, request: PlanRequest) -> tuple[PlanResult, str]:
        """A plan to the keeper's waiting place or landing spot."""
        assert self.keeper.point is not None  # only called with a waiting place or landing spot chosen
        return self.planner.plan(replace(request, goal=self.keeper.point)), self.keeper.kind

    def _become_urgent(self, request: PlanRequest) -> PlanResult | None:
        """Boxed in by priorities? If ranking above every non-urgent robot lets a plan reach the goal
        cleanly, take that rank (and that plan) and give it ``urgent_max_s`` to make progress."""
        if self._urgent_since is not None or not request.peers or request.t_now < self._urgent_again_at:
            return None
        ranked = replace(request, priority=rank(self.spec.priority, True))
        result = self.planner.plan(ranked)
        if not _clean(result):
            return None
        self._urgent_since = request.t_now
        self.keeper.back_to_goal(request.t_now)
        return result

    def _release_urgency(self, t: float) -> None:
        """Urgency lasts while it brings progress toward the goal: it ends after ``urgent_max_s``
        without any (then rests as long)."""
        since = self._urgent_since
        if since is None:
            return
        # Not at the first progress: corridor seed 1 gave the rank back one step into a corridor a
        # higher robot was in, which then came on while this one backed out, and again (10 s lost).
        if t - self.keeper.last_progress(since) > self.spec.target.urgent_max_s:
            # It did not help (the robots ahead may be stuck themselves): wait as long before trying again.
            self._urgent_since = None
            self._urgent_again_at = t + self.spec.target.urgent_max_s

    def _choose_fallback(self, request: PlanRequest) -> None:
        """Land next to a pad blocked long enough, else keep (or find) a waiting place nobody crowds."""
        keeper, t = self.keeper, request.t_now
        if keeper.kind != LAND_NEAR and keeper.may_land_near(t) and self._go_land_near(request):
            return
        # The current place is kept while nobody is predicted in its footprint itself; it was chosen
        # with the hold margin as well, so a prediction at that margin's edge does not flip the
        # robot between a landing spot and a waiting place every second.
        if keeper.kind != GOAL and keeper.point is not None \
                and not self._crowded(request, keeper.point[None, :2], margin_m=0.0)[0]:
            return
        if keeper.kind == LAND_NEAR and self._go_land_near(request):
            return
        place = self._waiting_place(request)
        if place is not None:
            keeper.go(WAIT, place, t)

    def _go_land_near(self, request: PlanRequest) -> bool:
        """Aim at a free, uncrowded spot next to the pad, if there is one."""
        spot = self._landing_spot(request)
        if spot is not None:
            self.keeper.go(LAND_NEAR, spot, request.t_now)
        return spot is not None

    def _crowded(self, request: PlanRequest, xy: np.ndarray, margin_m: float | None = None) -> np.ndarray:
        """(N,) whether people are predicted in the robot's footprint (grown by ``margin_m``, the planner's
        hold margin by default) at each point at the window's end."""
        if request.risk is None or len(xy) == 0:
            return np.zeros(len(xy), dtype=bool)
        cfg = self.planner.config
        margin = cfg.human_hold_margin_m if margin_m is None else margin_m
        half = request.half_width[:2] + cfg.human_radius_m + margin
        at = np.full(len(xy), request.t_now + cfg.human_horizon_s)
        values = np.asarray(request.risk(np.asarray(xy, dtype=float), at, half), dtype=float)
        return ~(np.where(np.isfinite(values), values, 1.0) <= cfg.p_th)

    def _near_peers(self, request: PlanRequest, xy: np.ndarray) -> np.ndarray:
        """(N,) points within two robot boxes of where a peer is now or where its plan ends.

        Robots that all waited next to each other would box each other in (eval_swap
        seed 7: two robots 0.8 m apart, each start blocked by the other, for 50 s).
        """
        gap = 2.0 * float(np.max(request.half_width[:2])) + 0.5
        taken = [p for peer in request.peers
                 for p in (peer.trajectory.position_at(request.t_now), peer.trajectory.positions[-1])]
        return near_any(np.asarray(xy), np.asarray(taken).reshape(-1, 3)[:, :2], gap)

    def _landing_spot(self, request: PlanRequest) -> np.ndarray | None:
        goal = request.goal
        candidates = landing_candidates(goal[:2], self.spec.target.landing_radius_m, self.planner.lattice.resolution)
        free = np.array([self.planner.goal_free(np.array([x, y, goal[2]]), request.half_width) for x, y in candidates],
                        dtype=bool)
        clearance = 2.0 * float(np.max(request.half_width[:2])) + 0.1
        # A spot is crowded when someone is predicted in the landed robot's footprint itself: the
        # hold margin keeps a hovering robot out of a walker's way, but a robot on the floor with
        # its motors off is passed around, and the way there is checked like any plan (two_rooms
        # seed 0: a pair standing 1.1 m from the pad left no spot within the margin).
        crowded = self._crowded(request, candidates, margin_m=0.0)
        spot = landing_spot(candidates, free, crowded, np.asarray(self.spec.other_pads), clearance)
        return None if spot is None else np.array([spot[0], spot[1], goal[2]])

    def _waiting_place(self, request: PlanRequest) -> np.ndarray | None:
        if self.waiting is None:
            return None
        crowded = self._crowded(request, self.waiting.points) | self._near_peers(request, self.waiting.points)
        place = waiting_place(self.waiting, request.position[:2], request.goal[:2], crowded)
        return None if place is None else np.array([place[0], place[1], self.planner.config.flight_height_m])

    def _predict(self, inputs: PlanningInputs) -> tuple[list, int]:
        rejected = 0
        for human_id, observations in inputs.observations.items():
            predictor = self._predictors.get(human_id)
            if predictor is None:
                predictor = self._predictors[human_id] = self.predictor_factory(self.prediction_model, human_id)
            for t, x, y in observations:
                try:
                    predictor.observe(t, (x, y))
                    self._last_seen[human_id] = (x, y)
                except PredictionError as exc:
                    rejected += 1
                    log.debug("observation of %s rejected: %s", human_id, exc)
        predictions = []
        here = None if inputs.pose is None else np.asarray(inputs.pose.position[:2])
        for human_id, predictor in self._predictors.items():
            last = self._last_seen.get(human_id)
            if here is not None and last is not None \
                    and np.hypot(*(np.asarray(last) - here)) > self.spec.relevance_radius_m:
                continue
            try:
                predictions.append(predictor.predict(inputs.t_now))
            except PredictionError:
                continue
        return predictions, rejected

    def _standing_plan(self, inputs: PlanningInputs, teb, state: PlanState, common: dict) -> PlanningOutputs:
        """A hover where the drone is; e-stopped, a box from there down to the floor."""
        assert inputs.pose is not None  # run() stands only with a pose
        position = np.asarray(inputs.pose.position, dtype=float).copy()
        teb = np.asarray(teb, dtype=float).copy()
        if state == "estopped" and position[2] > GROUND_Z_M:
            teb[2] += position[2] / 2
            position[2] /= 2
        t = inputs.t_now
        plan = Plan(Trajectory.hover(t, position), made_at=t, committed_until=t + self.spec.commit_horizon_s)
        return PlanningOutputs(plan, state, False, vector3(teb), **common)


def _clean(result: PlanResult) -> bool:
    """The plan reaches the goal with every constraint holding and nobody assumed to move on."""
    return result.status == "ok" and bool(result.reaches_goal) and result.outcome is not PlanOutcome.ASSUMING_MOVE_ON
