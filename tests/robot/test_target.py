"""The target keeper: a robot that cannot reach its goal neither hovers forever nor gives up too soon."""

from __future__ import annotations

import numpy as np
import pytest

from scaffold_agents.robot.target import GOAL, LAND_NEAR, WAIT, TargetKeeper, TargetSettings

GOAL_XYZ = np.array([5.0, 5.0, 0.0])
SETTINGS = TargetSettings(stuck_after_s=10.0, land_near_after_s=15.0, progress_m=0.5, retry_period_s=1.0)


def _run(keeper: TargetKeeper, positions, pad_blocked=False, t0=0.0, dt=0.1):
    t = t0
    for p in positions:
        keeper.observe(t, np.asarray(p, dtype=float), GOAL_XYZ, pad_blocked)
        t += dt
    return t - dt


def test_a_robot_making_progress_is_never_stuck():
    keeper = TargetKeeper(SETTINGS)
    t = _run(keeper, [(1.0 + 0.013 * k, 5.0, 1.0) for k in range(300)])  # 30 s at 0.13 m/s
    assert not keeper.stuck(t)


def test_postponing_at_one_distance_is_stuck_after_the_bound_and_not_before():
    keeper = TargetKeeper(SETTINGS)
    hover = [(3.0, 5.0, 1.0)] * 100  # 9.9 s of "the humans near the way will move on"
    t = _run(keeper, hover)
    assert not keeper.stuck(t)
    keeper.observe(t + 0.15, np.array([3.0, 5.0, 1.0]), GOAL_XYZ, False)
    assert keeper.stuck(t + 0.15)


def test_creeping_less_than_the_progress_step_is_no_progress():
    keeper = TargetKeeper(SETTINGS)
    t = _run(keeper, [(3.0 + 0.004 * k, 5.0, 1.0) for k in range(110)])  # 0.44 m in 11 s
    assert keeper.stuck(t)


def test_the_pad_must_stay_blocked_for_the_whole_bound_before_landing_near_it():
    keeper = TargetKeeper(SETTINGS)
    t = _run(keeper, [(5.0, 5.0, 1.0)] * 140, pad_blocked=True)  # 13.9 s
    assert not keeper.may_land_near(t)
    t = _run(keeper, [(5.0, 5.0, 1.0)] * 25, pad_blocked=False, t0=t + 0.1)  # someone stepped off
    t = _run(keeper, [(5.0, 5.0, 1.0)] * 140, pad_blocked=True, t0=t + 0.1)
    assert not keeper.may_land_near(t)
    t = _run(keeper, [(5.0, 5.0, 1.0)] * 20, pad_blocked=True, t0=t + 0.1)
    assert keeper.may_land_near(t)


def test_a_pad_blocked_with_gaps_shorter_than_the_clear_bound_stays_blocked():
    # A person standing by the pad at the edge of the footprint: "blocked" drops out for a cycle
    # or three now and then. Those gaps must not restart the bound (two_rooms seed 0: the robot
    # waited 39 s by a pad two people stood by, and never landed next to it).
    keeper = TargetKeeper(SETTINGS)
    t = -0.1
    for _ in range(8):  # 8 x 2 s, each with a 0.3 s gap
        t = _run(keeper, [(5.0, 5.0, 1.0)] * 17, pad_blocked=True, t0=t + 0.1)
        t = _run(keeper, [(5.0, 5.0, 1.0)] * 3, pad_blocked=False, t0=t + 0.1)
    assert t > SETTINGS.land_near_after_s and keeper.may_land_near(t)


def test_away_from_the_goal_it_retries_the_goal_once_per_period_and_goes_back_when_it_can():
    keeper = TargetKeeper(SETTINGS)
    _run(keeper, [(3.0, 5.0, 1.0)] * 5)
    assert not keeper.retry_due(1.0)  # aiming at the goal: nothing to retry
    keeper.go(WAIT, np.array([0.5, 0.5, 1.0]), 1.0)
    assert keeper.kind == WAIT and not keeper.retry_due(1.5)
    assert keeper.retry_due(2.0) and not keeper.retry_due(2.5) and keeper.retry_due(3.0)
    keeper.back_to_goal(3.0)
    assert keeper.kind == GOAL and keeper.point is None and not keeper.stuck(3.0)
    keeper.observe(12.9, np.array([3.0, 5.0, 1.0]), GOAL_XYZ, False)
    assert not keeper.stuck(12.9)  # a fresh progress clock after going back


def test_a_new_goal_starts_afresh():
    keeper = TargetKeeper(SETTINGS)
    t = _run(keeper, [(3.0, 5.0, 1.0)] * 120, pad_blocked=True)
    keeper.go(LAND_NEAR, np.array([5.5, 5.0, 0.0]), t)
    keeper.observe(t + 0.1, np.array([3.0, 5.0, 1.0]), np.array([1.0, 1.0, 0.0]), False)
    assert keeper.kind == GOAL and not keeper.stuck(t + 0.1) and not keeper.may_land_near(t + 0.1)


def test_only_waiting_and_landing_near_are_fallbacks():
    with pytest.raises(ValueError):
        TargetKeeper(SETTINGS).go(GOAL, np.zeros(3), 0.0)


def test_going_back_to_the_goal_restarts_the_blocked_pad_bound():
    # A clean plan onto the pad means it is free now: without a fresh bound the robot swapped
    # between its pad and a landing spot every time the prediction wavered.
    keeper = TargetKeeper(SETTINGS)
    t = _run(keeper, [(5.0, 5.0, 1.0)] * 160, pad_blocked=True)
    assert keeper.may_land_near(t)
    keeper.go(LAND_NEAR, np.array([5.5, 5.0, 0.0]), t)
    keeper.back_to_goal(t + 0.1)
    t = _run(keeper, [(5.0, 5.0, 1.0)] * 20, pad_blocked=True, t0=t + 0.2)
    assert not keeper.may_land_near(t)
