"""Build the pure blocks one robot runs, from the fleet file (shared by the robot process
and the evaluation harness, so both fly exactly the same controller, predictor and planner)."""

from __future__ import annotations

from scaffold_agents.human_pred.fleet import model_from_fleet
from scaffold_agents.robot.fastrack.cache import load_or_compute
from scaffold_agents.robot.fastrack.controller import ActuatorMap, TrackingController
from scaffold_agents.robot.fastrack.params import FastrackParams
from scaffold_agents.robot.node import Blocks
from scaffold_agents.robot.planner.planner import TrajectoryPlanner, warm_up
from scaffold_agents.robot.planner.problem import PlannerConfig
from scaffold_agents.runtime.config import Fleet


def build_blocks(fleet: Fleet, robot_id: str) -> Blocks:
    robot_type = fleet.robot_type(robot_id)
    solution = load_or_compute(FastrackParams.from_robot_type(robot_type))
    controller = TrackingController(solution, ActuatorMap.from_robot_type(robot_type))
    config = PlannerConfig.from_fleet(fleet)
    warm_up(config)
    return Blocks(
        controller=controller,
        tracking_error_bound_m=solution.tracking_error_bound_m,
        prediction_model=model_from_fleet(fleet),
        planner=TrajectoryPlanner(config),
    )
