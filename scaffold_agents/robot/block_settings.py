"""The pure blocks' settings from the fleet file: the one place where a block's inputs meet the fleet's model.

The blocks (``robot/planner``, ``human_pred``, ``robot/fastrack``) take plain numbers and
never see a ``Fleet``; the robot process, the harness, the benchmarks and the recorder build
their settings here.
"""

from __future__ import annotations

from typing import Any

from scaffold_agents.human_pred.grid import Box2
from scaffold_agents.human_pred.predictor import ModelSettings, PredictionModel
from scaffold_agents.robot.planner.problem import PlannerConfig
from scaffold_agents.runtime.config import Fleet

# PlannerConfig fields the fleet file holds under the same name, by section.
_PLANNER_FIELDS_BY_SECTION = {
    "planner": ("resolution_m", "flight_height_m", "z_levels", "max_plan_duration_s", "goal_tolerance_m"),
    "safety": ("p_th", "human_height_m", "clock_skew_bound_s", "delay_bound_s"),
    "timing": ("planning_rate_hz", "commit_horizon_s", "peer_timeout_s"),
}


def planner_config_from_fleet(fleet: Fleet, **overrides: Any) -> PlannerConfig:
    """The planner's settings from a validated fleet file; keyword arguments override single fields."""
    values: dict[str, Any] = {name: getattr(getattr(fleet, section), name)
                              for section, names in _PLANNER_FIELDS_BY_SECTION.items() for name in names}
    values.update(
        arena_min=tuple(fleet.arena.min),
        arena_max=tuple(fleet.arena.max),
        obstacles=tuple((tuple(o.min), tuple(o.max)) for o in fleet.obstacles),
        human_speed_mps=walking_speed_bound(fleet),
        human_horizon_s=fleet.prediction.horizon_s,
        human_check_step_s=min(0.05, fleet.prediction.time_step_s),
    )
    if fleet.humans:
        values["human_radius_m"] = max(h.radius_m for h in fleet.humans)
    values.update(overrides)
    return PlannerConfig(**values)


def walking_speed_bound(fleet: Fleet) -> float:
    """The fastest a predicted human moves: the predictor's fastest speed class.

    The dense risk sampling grows each footprint by this speed times half a slice,
    which is only sound if no predicted human moves faster (pass the prediction
    model's ``reach_speed`` explicitly when it is configured differently).
    """
    return float(fleet.prediction.human_speed_mps) * max(1.0, max(ModelSettings().speed_factors))


def arena_xy(fleet: Fleet) -> tuple[tuple[float, float], tuple[float, float]]:
    return (fleet.arena.min[0], fleet.arena.min[1]), (fleet.arena.max[0], fleet.arena.max[1])


def obstacles_xy(fleet: Fleet) -> list[Box2]:
    """Obstacle footprints on the floor (humans walk on it, so only x and y matter)."""
    return [((o.min[0], o.min[1]), (o.max[0], o.max[1])) for o in fleet.obstacles]


def model_from_fleet(fleet: Fleet, settings: ModelSettings = ModelSettings(), **overrides: Any) -> PredictionModel:
    """The fleet's prediction model: arena, obstacles, candidate goals and ``[prediction]`` settings.

    ``overrides`` replace keyword arguments of :class:`PredictionModel` (e.g. ``betas=[10.0]``).
    """
    p = fleet.prediction
    lo, hi = arena_xy(fleet)
    kwargs: dict[str, Any] = dict(
        arena_min=lo,
        arena_max=hi,
        obstacles=obstacles_xy(fleet),
        goals=fleet.candidate_goals(),
        betas=list(p.betas),
        resolution_m=p.grid_resolution_m,
        horizon_s=p.horizon_s,
        time_step_s=p.time_step_s,
        speed_mps=p.human_speed_mps,
        mixing_per_s=p.mixing_per_s,
        settings=settings,
    )
    kwargs.update(overrides)
    return PredictionModel(**kwargs)
