"""Dynamic re-prioritisation: a low-priority robot boxed in by a higher-priority tube gets through.

A corridor 1.2 m wide joins two halves of a room; a higher-priority robot
publishes a plan that hovers in the corridor for a minute. Its uncommitted
remainder is a tube the lower-priority robot must avoid (rule 4), so no plan
reaches the goal. After ``stuck_wait_after_s`` without progress the robot
finds that ranking above the other robot would let it through, declares
itself urgent, and plans through (the other robot, now ranking below, must
avoid its tube; both still avoid each other's committed parts, rule 3).
"""

from __future__ import annotations

import numpy as np
import pytest

from scaffold_agents.robot.blocks import build_planning_cycle
from scaffold_agents.robot.planner.problem import PeerPlan, rank
from scaffold_agents.robot.planner.trajectory import Trajectory
from scaffold_agents.robot.planning import OwnPose, PlanningInputs
from scaffold_agents.runtime.config import Fleet, load_fleet
from tests.fleets import ROOT

T0 = 1_700_000_000.0


def _corridor_fleet() -> Fleet:
    data = load_fleet(ROOT / "deploy" / "pair.toml").model_dump()
    data["obstacles"] = [{"name": "wall_s", "min": (3.5, 0.0, 0.0), "max": (4.5, 2.4, 2.5)},
                         {"name": "wall_n", "min": (3.5, 3.6, 0.0), "max": (4.5, 6.0, 2.5)}]
    data["robots"][0].update(start=(6.0, 3.0, 0.0), goal=(1.0, 3.0, 0.0))  # cf1, priority 0: the blocker
    data["robots"][1].update(start=(7.0, 3.0, 0.0), goal=(1.0, 5.0, 0.0))  # cf2, priority 1: boxed in
    data["humans"] = []
    data["prediction"]["goals"] = [(0.5, 3.0), (7.5, 3.0)]
    data["planner"]["stuck_wait_after_s"] = 3.0
    return Fleet.model_validate(data)


@pytest.fixture(scope="module")
def fleet() -> Fleet:
    return _corridor_fleet()


def _blocker(t: float) -> PeerPlan:
    """cf1 hovering in the middle of the corridor for a minute, freshly replanned at ``t``."""
    hover = Trajectory.from_waypoints(np.array([t, t + 60.0]), np.array([[4.0, 3.0, 1.0], [4.0, 3.0, 1.0]]))
    return PeerPlan("cf1", 0, hover, np.full(3, 0.1), 0.05, 0.4, t, t + 0.6)


def _fly(cycle, t_end: float, t: float = T0, previous=None):
    pose = OwnPose(T0, (6.0, 3.0, 1.0), (0.0, 0.0, 0.0))
    outputs = []
    while t < t_end:
        inputs = PlanningInputs(t_now=t, mode="flying", wants_flight=True, goal=(1.0, 5.0, 0.0),
                                pose=OwnPose(t, pose.position, pose.velocity), pose_age_s=0.01, observations={},
                                peers=(_blocker(t),), previous=previous)
        out = cycle.run(inputs)
        previous = out.plan
        outputs.append((t, out))
        t += 0.1
    return outputs


def test_rank_puts_an_urgent_robot_ahead_of_every_other_and_keeps_the_order_between_urgent_ones():
    assert rank(5, True) < rank(0, False)
    assert rank(0, True) < rank(5, True)
    assert rank(3, False) == 3


def test_a_robot_boxed_in_by_a_higher_priority_tube_declares_itself_urgent_and_gets_a_plan_to_its_goal(fleet):
    cycle = build_planning_cycle(fleet, "cf2")
    outputs = _fly(cycle, T0 + 5.0)
    before = [o for t, o in outputs if t < T0 + 2.9]
    assert before and not any(o.urgent for o in before)
    assert not any(o.status == "ok" and "reached goal" == o.reason for o in before), "the tube must block the way"
    urgent = [(t, o) for t, o in outputs if o.urgent]
    assert urgent, "boxed in for stuck_wait_after_s: the robot must raise its rank"
    t_first, first = urgent[0]
    assert t_first >= T0 + 3.0 - 1e-6
    assert first.status == "ok" and first.plan.trajectory.positions[-1][:2].tolist() == [1.0, 5.0]


def test_an_urgent_robot_that_makes_no_progress_gives_its_rank_up(fleet):
    cycle = build_planning_cycle(fleet, "cf2")
    outputs = _fly(cycle, T0 + 3.0 + fleet.planner.stuck_wait_after_s + 20.0 + 1.0)  # urgent_max_s is 20 s
    flags = [o.urgent for _, o in outputs]
    assert any(flags) and not flags[-1]


def _yielding_blocker(t: float, yields: bool) -> PeerPlan:
    """cf1 as it answers ranks: out of the corridor, aside, while cf2 outranks it; back in otherwise."""
    if not yields:
        return _blocker(t)
    aside = Trajectory.from_waypoints(np.array([t, t + 60.0]), np.array([[6.5, 0.8, 1.0], [6.5, 0.8, 1.0]]))
    return PeerPlan("cf1", 0, aside, np.full(3, 0.1), 0.05, 0.4, t, t + 0.6)


def test_an_urgent_robot_keeps_its_rank_while_it_gains_ground_and_gets_through(fleet):
    # Corridor seed 1 (2026-12-21): urgency given back at the first 0.5 m of progress left the
    # robot one step into a corridor the higher robot still needed; each backed out for the other.
    cycle = build_planning_cycle(fleet, "cf2")
    t, previous, position, flags = T0, None, np.array([6.0, 3.0, 1.0]), [False]
    while t < T0 + 40.0 and position[0] > 2.0:
        inputs = PlanningInputs(t_now=t, mode="flying", wants_flight=True, goal=(1.0, 5.0, 0.0),
                                pose=OwnPose(t, tuple(position), (0.0, 0.0, 0.0)), pose_age_s=0.01,
                                observations={}, peers=(_yielding_blocker(t, flags[-1]),), previous=previous)
        out = cycle.run(inputs)
        previous = out.plan
        flags.append(out.urgent)
        t += 0.1
        position = np.asarray(previous.trajectory.position_at(t))  # the drone tracks its plan
    first = flags.index(True)
    assert position[0] <= 2.0, f"still at {position} after 40 s: the robot did not get through"
    assert all(flags[first:]), "the rank went back while the robot was still gaining ground"


def test_a_robot_on_its_pad_promises_to_stay_before_its_first_flight_plan(fleet):
    # The agreement test's TEB violation (2026-12-20): the first cycle took 0.95 s, and its
    # flight plan, spliced from nothing, had climbed 0.38 m by the time the drone got it.
    cycle = build_planning_cycle(fleet, "cf2")
    pad = (7.0, 3.0, 0.0)

    def inputs(t, previous):
        return PlanningInputs(t_now=t, mode="grounded", wants_flight=True, goal=(1.0, 5.0, 0.0),
                              pose=OwnPose(t, pad, (0.0, 0.0, 0.0)), pose_age_s=0.01, observations={},
                              peers=(), previous=previous)

    first = cycle.run(inputs(T0, None))
    assert not first.is_flight and first.state == "grounded"
    assert np.allclose(first.plan.trajectory.position_at(T0 + 5.0), pad)
    # Even a second cycle that took longer than a planning period starts on the pad.
    second = cycle.run(inputs(T0 + 0.4, first.plan))
    assert second.is_flight and second.plan is not None
    assert np.allclose(second.plan.trajectory.position_at(T0 + 0.55), pad)
