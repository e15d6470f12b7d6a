"""One planning cycle: predict every human, then plan; plain data in, plain data out.

:class:`PlanningCycle` owns what persists between cycles (one predictor per
human, the planner, the last plan, which the next one must continue) and
nothing else: no clock, no bus, no threads. The robot process runs it in a
worker process of its own so the planner never holds the tracking loop's GIL
(:mod:`scaffold_agents.robot.planning_worker`); the evaluation harness calls it
directly.

Which plan a cycle makes depends on the mission:

- flying (or about to take off): a search from the previous plan to the goal;
- on the pad (before take-off, after landing): a hover at the pad, a standing
  promise to stay put;
- holding on the onboard estimator (own mocap stale): a hover where we are,
  its tube grown by how far the drone may have drifted;
- e-stopped: a tube from where the drone is down to the floor, where it falls.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from scaffold_agents.human_pred.predictor import HumanPredictor, PredictionError, PredictionModel
from scaffold_agents.human_pred.risk import CollisionRisk
from scaffold_agents.robot.planner.planner import TrajectoryPlanner
from scaffold_agents.robot.planner.problem import Plan, PeerPlan, PlanRequest
from scaffold_agents.robot.planner.trajectory import Trajectory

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
    mode: str  # the mission mode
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
    state: str  # wire.Plan.state
    is_flight: bool  # a plan the tracker flies (else a standing promise)
    teb_m: tuple[float, float, float]
    status: str = "none"  # the planner's: "ok" | "escape" | "failed" | "none" (no search this cycle)
    reason: str = ""
    max_risk: float = 0.0
    plan_ms: float | None = None
    predict_ms: float = 0.0
    human_beta: dict[str, float] = field(default_factory=dict)
    rejected_observations: int = 0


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


# (pose age s, blind) -> (3,) TEB half-widths: the tables' bound grown for an old pose, or
# for a drone holding blind on its onboard estimator (see robot/fastrack/latency.py).
BoundFn = Callable[[float, bool], np.ndarray]


class PlanningCycle:
    def __init__(self, spec: RobotPlanningSpec, planner: TrajectoryPlanner, prediction_model: PredictionModel,
                 bound: BoundFn, predictor_factory: Callable[[PredictionModel, str], HumanPredictor] = HumanPredictor
                 ) -> None:
        self.spec = spec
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
        common = dict(predict_ms=predict_ms, human_beta=beta, rejected_observations=rejected)
        pose = inputs.pose
        teb = tuple(float(v) for v in self.bound(inputs.pose_age_s, inputs.mode == "holding"))
        if pose is None:
            return PlanningOutputs(None, "grounded", False, teb, **common)
        if inputs.mode in ("estopped", "failed"):
            return self._standing_plan(inputs, teb, "estopped" if inputs.mode == "estopped" else "grounded", common)
        if inputs.mode == "holding":
            return self._standing_plan(inputs, teb, "fallback", common)
        if not inputs.wants_flight:
            return self._standing_plan(inputs, teb, "grounded", common)
        previous = inputs.previous
        risk = CollisionRisk(predictions) if predictions else None
        request = PlanRequest(
            t_now=inputs.t_now,
            position=np.asarray(pose.position),
            velocity=np.asarray(pose.velocity) if previous is None else np.zeros(3),
            goal=np.asarray(inputs.goal, dtype=float),
            speed_mps=self.spec.speed_mps,
            teb_m=np.asarray(teb),
            body_radius_m=self.spec.body_radius_m,
            priority=self.spec.priority,
            peers=inputs.peers,
            risk=risk.probability if risk is not None else None,
            risk_per_human=risk.per_human if risk is not None else None,
            previous=previous,
        )
        result = self.planner.plan(request)
        return PlanningOutputs(
            result.plan, "fallback" if result.status == "failed" else "nominal", True, teb,
            status=result.status, reason=result.reason, max_risk=float(result.max_risk),
            plan_ms=float(result.stats.total_ms), **common,
        )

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
            if here is not None and last is not None and np.hypot(*(np.asarray(last) - here)) > self.spec.relevance_radius_m:
                continue
            try:
                predictions.append(predictor.predict(inputs.t_now))
            except PredictionError:
                continue
        return predictions, rejected

    def _standing_plan(self, inputs: PlanningInputs, teb, state: str, common: dict) -> PlanningOutputs:
        """A hover where the drone is; e-stopped, a box from there down to the floor."""
        position = np.asarray(inputs.pose.position, dtype=float).copy()
        teb = np.asarray(teb, dtype=float).copy()
        if state == "estopped" and position[2] > GROUND_Z_M:
            teb[2] += position[2] / 2
            position[2] /= 2
        t = inputs.t_now
        plan = Plan(Trajectory.hover(t, position), made_at=t, committed_until=t + self.spec.commit_horizon_s)
        return PlanningOutputs(plan, state, False, tuple(float(v) for v in teb), **common)
