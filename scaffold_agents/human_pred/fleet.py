"""Build the predictor's static model from a fleet file (the only place that knows pydantic)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from scaffold_agents.human_pred.grid import Box2
from scaffold_agents.human_pred.predictor import ModelSettings, PredictionModel

if TYPE_CHECKING:
    from scaffold_agents.runtime.config import Fleet


def arena_xy(fleet: "Fleet") -> tuple[tuple[float, float], tuple[float, float]]:
    return (fleet.arena.min[0], fleet.arena.min[1]), (fleet.arena.max[0], fleet.arena.max[1])


def obstacles_xy(fleet: "Fleet") -> list[Box2]:
    """Obstacle footprints on the floor (humans walk on it, so only x and y matter)."""
    return [((o.min[0], o.min[1]), (o.max[0], o.max[1])) for o in fleet.obstacles]


def model_from_fleet(fleet: "Fleet", settings: ModelSettings = ModelSettings(), **overrides) -> PredictionModel:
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
