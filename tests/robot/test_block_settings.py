"""The blocks' settings read from the fleet file: every number lands in its field."""

from __future__ import annotations

import pytest

from scaffold_agents.human_pred.predictor import ModelSettings
from scaffold_agents.robot.block_settings import model_from_fleet, planner_config_from_fleet
from scaffold_agents.runtime.config import load_fleet
from tests.conftest import ROOT


@pytest.fixture(scope="module")
def fleet():
    return load_fleet(ROOT / "deploy" / "paper.toml")


def test_the_planner_config_is_the_fleets(fleet):
    config = planner_config_from_fleet(fleet)
    assert (config.arena_min, config.arena_max) == (tuple(fleet.arena.min), tuple(fleet.arena.max))
    assert config.obstacles == tuple((tuple(o.min), tuple(o.max)) for o in fleet.obstacles) and config.obstacles
    assert (config.resolution_m, config.flight_height_m, config.z_levels, config.max_plan_duration_s,
            config.goal_tolerance_m) == (fleet.planner.resolution_m, fleet.planner.flight_height_m,
                                         fleet.planner.z_levels, fleet.planner.max_plan_duration_s,
                                         fleet.planner.goal_tolerance_m)
    assert (config.p_th, config.human_height_m, config.clock_skew_bound_s, config.delay_bound_s) == (
        fleet.safety.p_th, fleet.safety.human_height_m, fleet.safety.clock_skew_bound_s, fleet.safety.delay_bound_s)
    assert (config.planning_rate_hz, config.commit_horizon_s, config.peer_timeout_s) == (
        fleet.timing.planning_rate_hz, fleet.timing.commit_horizon_s, fleet.timing.peer_timeout_s)
    assert config.human_radius_m == max(h.radius_m for h in fleet.humans)
    assert config.human_horizon_s == fleet.prediction.horizon_s
    assert config.human_check_step_s == min(0.05, fleet.prediction.time_step_s)
    # The fastest speed class the predictor can put a human in, not the nominal walking speed.
    fastest = fleet.prediction.human_speed_mps * max(ModelSettings().speed_factors)
    assert config.human_speed_mps == pytest.approx(fastest)
    assert config.human_speed_mps > fleet.prediction.human_speed_mps


def test_keyword_arguments_override_single_fields(fleet):
    config = planner_config_from_fleet(fleet, p_th=0.2, resolution_m=0.25)
    assert (config.p_th, config.resolution_m) == (0.2, 0.25)
    assert config.commit_horizon_s == fleet.timing.commit_horizon_s
    with pytest.raises(TypeError):
        planner_config_from_fleet(fleet, no_such_field=1.0)


def test_the_prediction_model_is_the_fleets(fleet):
    model = model_from_fleet(fleet, betas=[10.0])
    assert list(model.betas) == [10.0]
    assert model.speed == fleet.prediction.human_speed_mps
    assert len(model.goal_points) == len(fleet.candidate_goals())
