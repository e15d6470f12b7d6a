"""Where a robot whose pad stays blocked lands: the planning cycle's choice of spot, against real risk."""

from __future__ import annotations

import numpy as np
import pytest

from scaffold_agents.robot.planner.planner import TrajectoryPlanner
from scaffold_agents.robot.planner.problem import PlanRequest
from scaffold_agents.robot.planning import PlanningCycle, RobotPlanningSpec
from scaffold_agents.robot.target import TargetSettings
from tests.robot.planner.scenes import RADIUS, T0, TEB, Walker, WalkerRisk, config

PAD = np.array([4.0, 3.0, 0.0])


def _cycle(planner: TrajectoryPlanner) -> PlanningCycle:
    spec = RobotPlanningSpec(priority=0, speed_mps=0.4, body_radius_m=RADIUS, commit_horizon_s=0.6,
                             target=TargetSettings(landing_radius_m=0.5))
    # _landing_spot asks only the planner and the request; no prediction model or bound is used.
    return PlanningCycle(spec, planner, prediction_model=None, bound=lambda age, blind: TEB)


def test_a_spot_next_to_people_standing_by_the_pad_is_usable_when_nobody_is_predicted_on_it():
    # Two people stand on the pad's diagonals, each nearer every spot 0.5 m from the pad than the
    # hold margin would allow, but farther than the landed robot's footprint plus their radius
    # (two_rooms seed 0: a pair standing 1.1 m from the pad left no spot within the margin).
    planner = TrajectoryPlanner(config())
    cfg = planner.config
    footprint = float(TEB[0] + RADIUS + cfg.human_radius_m)
    assert cfg.human_hold_margin_m > 0.3
    # On the diagonals, d from the pad on both axes: Chebyshev d from the two spots beside each.
    d = footprint + 0.25
    standing = [Walker((PAD[0] - d, PAD[1] + d), (0.0, 0.0), T0, sigma=0.02),
                Walker((PAD[0] + d, PAD[1] - d), (0.0, 0.0), T0, sigma=0.02)]
    risk = WalkerRisk(standing)
    request = PlanRequest(t_now=T0, position=np.array([1.0, 1.0, 1.0]), goal=PAD, speed_mps=0.4, teb_m=TEB,
                          body_radius_m=RADIUS, priority=0, risk=risk, risk_per_human=risk.per_human)
    cycle = _cycle(planner)
    # Every spot lies within the hold margin of someone, so with the margin no spot would be left.
    spots = np.array([PAD[:2] + d for d in ([0.5, 0], [-0.5, 0], [0, 0.5], [0, -0.5])])
    assert cycle._crowded(request, spots).all()
    spot = cycle._landing_spot(request)
    assert spot is not None
    assert np.hypot(*(spot[:2] - PAD[:2])) <= 0.5 + 1e-9 and spot[2] == PAD[2]
    assert not cycle._crowded(request, spot[None, :2], margin_m=0.0)[0]


def test_a_landing_goal_nearer_a_wall_than_the_tube_allows_is_moved_in_where_it_fits():
    # Mocap back during a blind descent 0.16 m from a wall: "land where we are" there was refused
    # (goal_outside_arena) and the robot hovered beside it until stopped (bench faults, mocap_dropout_3s).
    from scaffold_agents.robot.planning import OwnPose, PlanningInputs

    planner = TrajectoryPlanner(config())
    lo = np.asarray(planner.config.arena_min)
    near_wall = np.array([lo[0] + 1.2, lo[1] + 0.16, 0.0])
    half = np.asarray(TEB) + RADIUS
    assert not planner.goal_free(near_wall, half)
    moved = planner.into_arena(near_wall, half)
    assert planner.goal_free(moved, half) and moved[0] == near_wall[0] and moved[2] == 0.0
    assert moved[1] == pytest.approx(lo[1] + half[1] + planner.config.clearance_m, abs=1e-5)  # as little as can be
    assert np.array_equal(planner.into_arena(PAD, half), PAD)  # a goal that fits is kept
    cycle = _cycle(planner)
    here = np.array([near_wall[0], moved[1] + 0.3, 0.5])
    inputs = PlanningInputs(t_now=T0, mode="landing", wants_flight=True, goal=tuple(near_wall),
                            pose=OwnPose(T0, here, np.zeros(3)), pose_age_s=0.0, observations={}, peers=(),
                            previous=None)
    out = cycle._fly(inputs, tuple(TEB), [], dict(predict_ms=0.0, human_beta={}, rejected_observations=0))
    assert out.status == "ok", (out.status, out.reason)
    # One TEB further in than the tube needs: wherever the tracker sets it down, it can take off again.
    landed = out.plan.trajectory.positions[-1]
    assert landed[1] == pytest.approx(moved[1] + TEB[1], abs=1e-5) and landed[0] == pytest.approx(moved[0])
    assert planner.goal_free(landed - np.array([0.0, TEB[1] * 0.99, 0.0]), half)


def test_a_landing_moved_in_from_a_wall_descends_while_the_pose_age_varies():
    # bench faults router_restart: mocap back during a blind descent by a wall, the robot hung at
    # 0.5 m for 109 s. The spot was moved in by the cycle's TEB, which grows with the pose's age:
    # a goal a few um elsewhere every cycle, so every plan started its descent one node later.
    from scaffold_agents.robot.planning import OwnPose, PlanningInputs

    planner = TrajectoryPlanner(config())
    lo = np.asarray(planner.config.arena_min)
    near_wall = (float(lo[0] + 1.2), float(lo[1] + 0.16), 0.0)
    spec = RobotPlanningSpec(priority=0, speed_mps=0.4, body_radius_m=RADIUS, commit_horizon_s=0.6)
    cycle = PlanningCycle(spec, planner, prediction_model=None,
                          bound=lambda age, blind: np.asarray(TEB) * (1.0 + min(age, 0.3)))
    t, previous = T0, None
    position = np.array([near_wall[0], lo[1] + 0.6, 0.5])
    while t < T0 + 8.0 and position[2] > 0.05:
        age = 0.01 + 0.03 * ((t - T0) * 10 % 3)  # 10-70 ms old, changing every cycle
        inputs = PlanningInputs(t_now=t, mode="landing", wants_flight=True, goal=near_wall,
                                pose=OwnPose(t - age, tuple(position), (0.0, 0.0, 0.0)), pose_age_s=age,
                                observations={}, peers=(), previous=previous)
        out = cycle.run(inputs)
        assert out.status == "ok", (out.status, out.reason)
        previous = out.plan
        t += 0.1
        position = np.asarray(previous.trajectory.position_at(t))  # the drone tracks its plan
    assert position[2] <= 0.05, f"still at {position} after 8 s"
