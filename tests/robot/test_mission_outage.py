"""The mission's rule for an outage (docs/safety.md, "When the router or the mocap goes away"):
hold, land after the mocap bound, fly on by itself once the mocap has been back for a while."""

from __future__ import annotations

from scaffold_agents.robot.mission import Drive, Mission, MissionInputs

GOAL = (5.0, 4.0, 0.0)


def _flying() -> Mission:
    mission = Mission(goal=GOAL, flight_height_m=1.0, goal_tolerance_m=0.1, mocap_land_after_s=1.0,
                      resume_after_s=0.6)
    mission.mode = "flying"
    return mission


def _step(mission: Mission, now: float, fresh: bool, position=(2.0, 2.0, 1.0), reference_z=1.0) -> Drive:
    return mission.step(MissionInputs(now=now, link_ok=True, pose_fresh=fresh, position=position,
                                      reference_z=reference_z, plan_reaches_goal=True))


def test_a_long_outage_lands_blind_and_flies_on_when_the_mocap_is_back():
    mission = _flying()
    assert _step(mission, 0.0, fresh=True) is Drive.TRACK
    assert _step(mission, 0.1, fresh=False) is Drive.HOLD_ONBOARD
    assert _step(mission, 1.2, fresh=False) is Drive.DESCEND_ONBOARD
    mission.onboard_descent_done()
    assert mission.mode == "grounded" and not mission.wants_flight()
    floor = (2.0, 2.1, 0.0)
    assert _step(mission, 9.0, fresh=False, position=floor) is Drive.MOTORS_OFF  # still no mocap
    assert _step(mission, 10.0, fresh=True, position=floor) is Drive.MOTORS_OFF
    assert _step(mission, 10.5, fresh=True, position=floor) is Drive.MOTORS_OFF and not mission.wants_flight()
    assert _step(mission, 10.7, fresh=True, position=floor, reference_z=None) is Drive.MOTORS_OFF
    assert mission.wants_flight() and mission.goal == GOAL  # the planner may now plan the take-off
    assert _step(mission, 10.8, fresh=True, position=floor) is Drive.TRACK and mission.mode == "taking_off"


def test_mocap_back_during_the_descent_lands_there_then_resumes_the_goal():
    mission = _flying()
    _step(mission, 0.0, fresh=True)
    _step(mission, 0.1, fresh=False)
    _step(mission, 1.2, fresh=False)
    assert _step(mission, 1.5, fresh=True, position=(2.0, 2.0, 0.8)) is Drive.TRACK
    assert mission.mode == "landing" and mission.goal[:2] == (2.0, 2.0)
    assert _step(mission, 4.0, fresh=True, position=(2.0, 2.0, 0.01), reference_z=0.0) is Drive.MOTORS_OFF
    assert mission.mode == "grounded" and mission.goal == GOAL
    _step(mission, 4.1, fresh=True, position=(2.0, 2.0, 0.0))
    _step(mission, 4.8, fresh=True, position=(2.0, 2.0, 0.0), reference_z=None)
    assert mission.wants_flight()


def test_a_blind_landing_on_the_pad_is_landed_and_a_land_command_wins():
    mission = _flying()
    _step(mission, 0.0, fresh=True)
    _step(mission, 0.1, fresh=False)
    _step(mission, 1.2, fresh=False)
    mission.onboard_descent_done()
    _step(mission, 2.0, fresh=True, position=GOAL)
    _step(mission, 2.7, fresh=True, position=GOAL)
    assert mission.mode == "landed" and mission.goal_reached and not mission.wants_flight()
    # An operator's landing during a blind descent replaces the goal it would have resumed.
    mission = _flying()
    _step(mission, 0.0, fresh=True)
    _step(mission, 0.1, fresh=False)
    _step(mission, 1.2, fresh=False)
    mission.command("land", None, (2.0, 2.0, 0.5))
    _step(mission, 1.3, fresh=True, position=(2.0, 2.0, 0.5), reference_z=0.5)
    _step(mission, 3.0, fresh=True, position=(2.0, 2.0, 0.01), reference_z=0.0)
    assert mission.mode == "landed"
