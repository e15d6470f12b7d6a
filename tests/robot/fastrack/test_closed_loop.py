"""Closed loop: the 6D quadcopter with attitude lag, control at 100 Hz on a delayed pose, against
adversarial planners and disturbances at their bounds, never leaves the TEB."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from scaffold_agents.robot.fastrack.closed_loop import ADVERSARIES, Plant, run_monte_carlo


@pytest.fixture(scope="module")
def plant(paper_robot_type) -> Plant:
    return Plant.from_robot_type(paper_robot_type)  # attitude lag on the angle: not quite the model


def test_over_100k_control_steps_never_leave_the_bound(paper_solution, paper_actuator, plant):
    result = run_monte_carlo(paper_solution, paper_actuator, plant, episodes=500, duration_s=2.5, seed=11)
    assert result.control_steps >= 100_000
    assert set(result.max_error_ratio_by_adversary) == set(ADVERSARIES)
    assert np.all(result.max_error_ratio <= 1.0), result.summary()
    # The adversaries do push: the worst episodes come close to the bound.
    assert np.all(result.max_error_ratio > 0.85), result.summary()
    # Both halves of the blend were exercised, and the state never left the tables' level set.
    assert result.mode_fractions["smooth"] > 0.2 and result.mode_fractions["optimal"] > 0.05
    assert np.all(result.max_value_over_level <= 1e-3), result.summary()


def test_the_optimal_controller_alone_also_holds(paper_solution, paper_actuator, plant):
    result = run_monte_carlo(paper_solution, paper_actuator, plant, episodes=120, duration_s=2.0, seed=5,
                             adversaries=("game", "random_dwell"), blend=False)
    assert result.mode_fractions["smooth"] == 0.0
    assert np.all(result.max_error_ratio <= 1.0), result.summary()


def test_disturbances_beyond_their_bounds_break_it(paper_solution, paper_actuator, plant):
    """The check can fail: wind three times stronger than the game allows gets out of the box."""
    stronger = dataclasses.replace(plant, disturbance_velocity_mps=3 * plant.disturbance_velocity_mps,
                                   disturbance_accel_mps2=3 * plant.disturbance_accel_mps2)
    result = run_monte_carlo(paper_solution, paper_actuator, stronger, episodes=100, duration_s=2.0, seed=2,
                             adversaries=("game",))
    assert np.all(result.max_error_ratio > 1.0), result.summary()


def test_unmodelled_latency_breaks_it(paper_solution, paper_actuator, plant):
    late = dataclasses.replace(plant, pose_latency_s=6 * plant.pose_latency_s)
    result = run_monte_carlo(paper_solution, paper_actuator, late, episodes=100, duration_s=2.0, seed=3,
                             adversaries=("game", "square_wave"))
    assert np.any(result.max_error_ratio > 1.0), result.summary()


def test_without_disturbance_the_smooth_controller_does_most_of_the_work(paper_solution, paper_actuator, plant):
    calm = dataclasses.replace(plant, disturbance_velocity_mps=0.0, disturbance_accel_mps2=0.0)
    # Only the planner moves (reversing at random, every 20 ms on average).
    result = run_monte_carlo(paper_solution, paper_actuator, calm, episodes=50, duration_s=2.0, seed=4,
                             adversaries=("random",))
    assert np.all(result.max_error_ratio <= 1.0)
    assert result.mode_fractions["smooth"] > 0.5


def test_an_asymmetric_thrust_range_iterates_longer_and_still_holds(tmp_path):
    """With more push up than down the z game converges more slowly; iterating until the level
    set stops rising (not a fixed horizon) keeps it invariant."""
    from scaffold_agents.robot.fastrack.controller import ActuatorMap
    from scaffold_agents.robot.fastrack.params import FastrackParams
    from scaffold_agents.robot.teb_cache import load_or_compute
    from scaffold_agents.runtime.config import RobotType

    robot_type = RobotType(thrust_min_mps2=8.81, thrust_max_mps2=12.81, mass_kg=0.03, planner_speed_mps=0.3,
                           disturbance_velocity_mps=0.1)
    solution = load_or_compute(FastrackParams.from_robot_type(robot_type), cache_dir=tmp_path)
    xy, z = solution.axes
    assert xy.converged and z.converged
    assert z.horizon_s / z.game.worst_case_period() > 1.5 * xy.horizon_s / xy.game.worst_case_period()
    assert np.all(solution.tracking_error_bound_m >= solution.analytic_bound_m)
    result = run_monte_carlo(solution, ActuatorMap.from_robot_type(robot_type), Plant.from_robot_type(robot_type),
                             episodes=200, duration_s=2.0, seed=8)
    assert np.all(result.max_error_ratio <= 1.0), result.summary()
    assert np.all(result.max_value_over_level <= 1e-3), result.summary()
