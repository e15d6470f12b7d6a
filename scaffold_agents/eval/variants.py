"""What decides for each robot in an episode: our system, its ablations, and the baselines.

Every variant runs inside the unchanged :class:`~scaffold_agents.robot.node.RobotNode`
with the FaSTrack controller from :func:`~scaffold_agents.robot.blocks.build_blocks`;
only the planning function differs, and only through constructor arguments of
the real classes:

| variant | planning cycle |
|---|---|
| ``scaffold`` | the robot's own :class:`~scaffold_agents.robot.planning.PlanningCycle`, as ``scaffold robot`` builds it |
| ``no_inflation`` | the same, with ``PlannerConfig.age_inflation=False`` (peers' plans taken as fresh) and the own TEB not grown for the pose's age: the delay study's ablation |
| ``constant_velocity`` | the same planner, humans predicted by :class:`~scaffold_agents.eval.constant_velocity.ConstantVelocityPredictor` |
| ``fixed_beta`` | the same, the predictor's model confidence fixed at the most rational beta (no adaptation) |
| ``no_priorities`` | the same, every robot planning as if it had the top priority: nobody follows anybody's plan beyond the commitments (independent planning; rule 3 still applies) |
| ``orca`` | :class:`~scaffold_agents.eval.orca.OrcaCycle`: ORCA (``pyrvo``) velocities from the same inputs, flown by the same tracker |

Building the predictor's model takes about a second per fleet, and a robot process
builds its own; the harness builds one per fleet *structure* (everything but the
humans' routes and the seed) and worker process, and shares it between robots and
episodes. It is read-only: every robot still has its own predictors and planner.
"""  # noqa: E501 (the table's rows cannot be wrapped)

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, Callable

from scaffold_agents.robot.planner.planner import TrajectoryPlanner
from scaffold_agents.robot.planning import PlanningCycle, RobotPlanningSpec
from scaffold_agents.runtime.config import Fleet

if TYPE_CHECKING:
    from scaffold_agents.human_pred.predictor import PredictionModel
    from scaffold_agents.robot.planner.fallback import WaitingMap
    from scaffold_agents.robot.planner.problem import PlannerConfig

VARIANTS = ("scaffold", "no_inflation", "constant_velocity", "fixed_beta", "no_priorities", "orca")

# The highest priority any fleet robot can have is 0; below it, every peer is "lower".
TOP_PRIORITY = -1


@dataclass
class _Template:
    spec: RobotPlanningSpec
    planner_config: PlannerConfig
    bound: Callable
    model: PredictionModel
    waiting: WaitingMap | None = None


_templates: dict[tuple, dict[str, _Template]] = {}
_models: dict[tuple, PredictionModel] = {}


def structure_key(fleet: Fleet) -> str:
    """Everything a robot's blocks depend on: the fleet without its humans' routes and the seed."""
    data = fleet.model_dump(mode="json", exclude={"humans", "sim", "zenoh", "links", "mocap"})
    data["human_radii"] = sorted({h.radius_m for h in fleet.humans})
    return json.dumps(data, sort_keys=True)


def _robot_templates(fleet: Fleet) -> dict[str, _Template]:
    """Per robot: its spec, the planner's config, the TEB function and the shared predictor model.

    ``build_planning_cycle`` runs once per robot type (it builds the model, compiles and
    loads the FaSTrack tables); the other robots of a type differ only in their spec.
    """
    key = (structure_key(fleet),)
    found = _templates.get(key)
    if found is None:
        from scaffold_agents.robot.blocks import build_planning_cycle, other_pads

        found = {}
        by_type: dict[str, PlanningCycle] = {}
        model = None
        for robot in fleet.robots:
            cycle = by_type.get(robot.type)
            if cycle is None:
                cycle = by_type[robot.type] = build_planning_cycle(fleet, robot.id)
            model = model or cycle.prediction_model
            spec = replace(cycle.spec, priority=robot.priority, speed_mps=fleet.robot_type(robot.id).planner_speed_mps,
                           body_radius_m=robot.body_radius_m, other_pads=other_pads(fleet, robot.id))
            found[robot.id] = _Template(spec, cycle.planner.config, cycle.bound, model, cycle.waiting)
        _templates[key] = found
    return found


def _fixed_beta_model(fleet: Fleet):
    key = (structure_key(fleet), "fixed_beta")
    model = _models.get(key)
    if model is None:
        from scaffold_agents.robot.block_settings import model_from_fleet

        model = _models[key] = model_from_fleet(fleet, betas=[max(fleet.prediction.betas)])
    return model


def planning_for(fleet: Fleet, robot_id: str, variant: str):
    """The planning function (``PlanningInputs -> PlanningOutputs``) robot ``robot_id`` runs in ``variant``."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r} (one of {', '.join(VARIANTS)})")
    template = _robot_templates(fleet)[robot_id]
    if variant == "orca":
        from scaffold_agents.eval.orca import OrcaCycle

        return OrcaCycle(fleet, robot_id, template.bound).run
    spec = replace(template.spec)
    config = template.planner_config
    bound = template.bound
    model = template.model
    factory = None
    if variant == "no_inflation":
        config = replace(config, age_inflation=False)
        fresh = template.bound

        def bound(pose_age_s: float, blind: bool, _fresh=fresh):
            # A stale own pose still grows the tube while holding blind (that is not the
            # age-aware inflation but the onboard estimator's drift); a late one does not.
            return _fresh(pose_age_s, True) if blind else _fresh(0.0, False)
    elif variant == "constant_velocity":
        from scaffold_agents.eval.constant_velocity import ConstantVelocityPredictor

        factory = ConstantVelocityPredictor
    elif variant == "fixed_beta":
        model = _fixed_beta_model(fleet)
    elif variant == "no_priorities":
        spec = replace(spec, priority=TOP_PRIORITY)
    kwargs: dict[str, Any] = {"predictor_factory": factory} if factory is not None else {}
    return PlanningCycle(spec, TrajectoryPlanner(config), model, bound, waiting=template.waiting, **kwargs).run
