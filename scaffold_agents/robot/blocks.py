"""Build the pure blocks one robot runs, from the fleet file.

Shared by the robot process and the evaluation harness, so both fly exactly
the same controller, predictor and planner.
"""

from __future__ import annotations

import numpy as np

from scaffold_agents.human_pred.predictor import PredictionModel
from scaffold_agents.robot.block_settings import model_from_fleet, planner_config_from_fleet
from scaffold_agents.robot.fastrack.controller import ActuatorMap, TrackingController
from scaffold_agents.robot.fastrack.latency import blind_drift_m, latency_growth_m
from scaffold_agents.robot.fastrack.params import FastrackParams
from scaffold_agents.robot.mission import MissionMode
from scaffold_agents.robot.node import Blocks, PlanningFn
from scaffold_agents.robot.planner.fallback import WaitingMap, people_traffic
from scaffold_agents.robot.planner.planner import TrajectoryPlanner, warm_up
from scaffold_agents.robot.planning import OwnPose, PlanningCycle, PlanningInputs, RobotPlanningSpec
from scaffold_agents.robot.target import TargetSettings
from scaffold_agents.robot.teb_cache import load_or_compute
from scaffold_agents.runtime.config import Fleet


def _solution(fleet: Fleet, robot_id: str):
    robot_type = fleet.robot_type(robot_id)
    return load_or_compute(FastrackParams.from_robot_type(robot_type), margin_m=robot_type.teb_margin_m)


def relevance_radius_m(fleet: Fleet, robot_id: str, teb_m) -> float:
    """How far a human may be and still matter in this cycle's prediction window.

    Over the window H a human moves at most v_h H (the model's own reach) and the robot
    at most sqrt(2) v_p H (per-axis speed limit, diagonal); add both footprints (the TEB
    grown for the worst pose age, the body and the human radius) and one grid cell of the
    predictor per side for rounding.
    """
    robot = fleet.robot(robot_id)
    horizon = fleet.prediction.horizon_s
    v_h = fleet.prediction.human_speed_mps
    v_p = fleet.robot_type(robot_id).planner_speed_mps
    human_radius = max((h.radius_m for h in fleet.humans), default=0.25)
    footprint = float(max(teb_m[0], teb_m[1])) + robot.body_radius_m + human_radius
    return (v_h + 2 ** 0.5 * v_p) * horizon + 2 * footprint + 2 * fleet.prediction.grid_resolution_m


def other_pads(fleet: Fleet, robot_id: str) -> tuple[tuple[float, float], ...]:
    """The other robots' start and goal pads (x, y): a landing spot keeps clear of them."""
    return tuple((float(p[0]), float(p[1])) for r in fleet.robots if r.id != robot_id for p in (r.start, r.goal))


def build_planning_cycle(fleet: Fleet, robot_id: str) -> PlanningCycle:
    robot = fleet.robot(robot_id)
    solution = _solution(fleet, robot_id)
    # A pose older than the fleet's delay bound plus the mocap timeout never reaches the
    # planner as "fresh" (the mission holds instead), so the growth is capped there.
    cap_s = fleet.safety.delay_bound_s + fleet.timing.mocap_timeout_s + fleet.safety.clock_skew_bound_s

    def bound(pose_age_s: float, blind: bool):
        if blind:
            return solution.tracking_error_bound_m + blind_drift_m(solution, pose_age_s)
        return solution.tracking_error_bound_m + latency_growth_m(solution, min(max(pose_age_s, 0.0), cap_s))

    config = planner_config_from_fleet(fleet)
    warm_up(config)
    spec = RobotPlanningSpec(
        priority=robot.priority,
        speed_mps=fleet.robot_type(robot_id).planner_speed_mps,
        body_radius_m=robot.body_radius_m,
        commit_horizon_s=fleet.timing.commit_horizon_s,
        relevance_radius_m=relevance_radius_m(fleet, robot_id, bound(cap_s, False)),
        other_pads=other_pads(fleet, robot_id),
        target=TargetSettings(stuck_after_s=fleet.planner.stuck_wait_after_s,
                              land_near_after_s=fleet.planner.pad_blocked_land_after_s,
                              landing_radius_m=fleet.planner.landing_radius_m),
    )
    planner, model = TrajectoryPlanner(config), model_from_fleet(fleet)
    waiting = waiting_map(planner, model, solution.tracking_error_bound_m + robot.body_radius_m,
                          spec.target.waiting_detour_m)
    cycle = PlanningCycle(spec, planner, model, bound, waiting=waiting)
    _exercise(PlanningCycle(spec, cycle.planner, cycle.prediction_model, bound), fleet, robot_id)
    return cycle


def waiting_map(planner: TrajectoryPlanner, model: PredictionModel, half_width, detour_m: float) -> WaitingMap:
    """Every node of the planner's flight level nearest the flight height, with its people traffic."""
    lattice = planner.lattice
    level = int(np.argmin(np.abs(lattice.levels - planner.config.flight_height_m)))
    ids = level * lattice.nx * lattice.ny + np.arange(lattice.nx * lattice.ny)
    points = lattice.positions(ids)
    free = np.array([planner.goal_free(p, np.asarray(half_width)) for p in points], dtype=bool)
    doors = model.goal_points
    traffic = people_traffic(model.graph.distances(points[:, :2], doors), model.graph.distances(doors, doors),
                             detour_m)
    return WaitingMap(points[:, :2].copy(), free, traffic)


def _exercise(cycle: PlanningCycle, fleet: Fleet, robot_id: str) -> None:
    """One throwaway cycle with a walking human near the start, so every kernel of the
    predictor, the risk and the planner is compiled (or loaded from numba's cache) before
    the first real cycle, which must take milliseconds, not the seconds a compile takes."""
    robot = fleet.robot(robot_id)
    x, y, _ = robot.start
    lo, hi = fleet.arena.min, fleet.arena.max
    hx = min(max(x + 1.5, lo[0] + 0.3), hi[0] - 0.3)
    t0 = 1.0e9
    walk = [(t0 + 0.05 * k, hx, min(max(y - 1.0 + 0.06 * k, lo[1] + 0.3), hi[1] - 0.3)) for k in range(20)]
    pose = OwnPose(t0 + 1.0, (x, y, fleet.planner.flight_height_m), (0.0, 0.0, 0.0))
    modes: tuple[tuple[MissionMode, bool], ...] = ((MissionMode.GROUNDED, False), (MissionMode.FLYING, True))
    for mode, wants in modes:
        cycle.run(PlanningInputs(t_now=t0 + 1.0, mode=mode, wants_flight=wants, goal=robot.goal,
                                 pose=pose, pose_age_s=0.01, observations={"warmup": walk}))


def build_blocks(fleet: Fleet, robot_id: str, planning: PlanningFn | None = None) -> Blocks:
    """The blocks for one robot; ``planning`` defaults to a cycle in this process."""
    robot_type = fleet.robot_type(robot_id)
    solution = _solution(fleet, robot_id)
    # Replay the commands over the oldest pose the mission still calls fresh.
    oldest_pose_s = fleet.safety.delay_bound_s + fleet.timing.mocap_timeout_s + fleet.safety.clock_skew_bound_s
    controller = TrackingController(solution, ActuatorMap.from_robot_type(robot_type), history_s=oldest_pose_s + 0.05)
    if planning is None:
        planning = build_planning_cycle(fleet, robot_id).run
    return Blocks(controller=controller, tracking_error_bound_m=solution.tracking_error_bound_m, planning=planning)


def prepare(fleet_path: str) -> None:
    """Compute every robot type's tables and compile every kernel once, so robot processes
    started together load them from the caches instead of each compiling its own."""
    from scaffold_agents.runtime.config import load_fleet

    fleet = load_fleet(fleet_path)
    done: set[str] = set()
    for robot in fleet.robots:
        if robot.type in done:
            continue
        done.add(robot.type)
        blocks = build_blocks(fleet, robot.id)  # builds and exercises the planning cycle
        blocks.controller.control((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.0, 0.0))


if __name__ == "__main__":
    import sys

    prepare(sys.argv[1])
