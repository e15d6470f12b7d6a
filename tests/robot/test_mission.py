"""The mission state machine's ordinary transitions (the outage rules: test_mission_outage.py)."""

from __future__ import annotations

from scaffold_agents.robot.mission import LANDED_NEAR_GOAL, Drive, Mission, MissionInputs

GOAL = (4.0, 3.0, 0.0)
START = (1.0, 1.0, 0.0)
HEIGHT = 1.0


def _mission(**kwargs) -> Mission:
    return Mission(goal=GOAL, flight_height_m=HEIGHT, goal_tolerance_m=0.1, mocap_land_after_s=1.0, **kwargs)


def _step(mission: Mission, now: float, position=START, reference_z: float | None = 0.0, *, link_ok: bool = True,
          fresh: bool = True) -> Drive:
    return mission.step(MissionInputs(now=now, link_ok=link_ok, pose_fresh=fresh, position=position,
                                      reference_z=reference_z, plan_reaches_goal=True))


def _fly_to_cruise(mission: Mission) -> None:
    assert _step(mission, 0.0, link_ok=False) is Drive.MOTORS_OFF
    assert _step(mission, 0.1) is Drive.MOTORS_OFF  # link up: grounded
    assert _step(mission, 0.2) is Drive.TRACK  # auto start with a plan: taking off
    assert _step(mission, 0.3, position=(1.0, 1.0, 0.5), reference_z=HEIGHT) is Drive.TRACK
    assert mission.mode == "taking_off"
    assert _step(mission, 0.4, position=(1.5, 1.5, 0.95), reference_z=HEIGHT) is Drive.TRACK
    assert mission.mode == "flying"


def test_a_whole_flight_goes_through_every_mode_in_order():
    mission = _mission()
    assert mission.mode == "starting"
    _fly_to_cruise(mission)
    # Near the pad, its reference coming down: landing.
    assert _step(mission, 5.0, position=(3.8, 2.9, 0.8), reference_z=0.5) is Drive.TRACK
    assert mission.mode == "landing"
    assert _step(mission, 5.5, position=(4.0, 3.0, 0.02), reference_z=0.0) is Drive.MOTORS_OFF
    assert (mission.mode, mission.goal_reached, mission.detail) == ("landed", True, "on the pad")
    assert [e.split(":")[0] for e in mission.events] == [
        "starting -> connecting", "connecting -> grounded", "grounded -> taking_off", "taking_off -> flying",
        "flying -> landing", "landing -> landed",
    ]
    # Landed on the goal: it stays down, even with auto_start.
    assert _step(mission, 6.0, position=(4.0, 3.0, 0.0)) is Drive.MOTORS_OFF
    assert mission.mode == "landed"
    assert not mission.wants_flight()


def test_grounded_waits_for_a_link_a_fresh_pose_and_a_plan():
    mission = _mission()
    _step(mission, 0.0)
    assert mission.mode == "grounded"
    assert _step(mission, 0.1, fresh=False) is Drive.MOTORS_OFF
    assert _step(mission, 0.2, reference_z=None) is Drive.MOTORS_OFF  # no plan yet
    assert _step(mission, 0.3, link_ok=False) is Drive.MOTORS_OFF
    assert mission.mode == "grounded"
    assert _step(mission, 0.4) is Drive.TRACK
    assert mission.mode == "taking_off"


def test_without_auto_start_it_takes_off_on_the_operators_command_only():
    mission = _mission(auto_start=False)
    _step(mission, 0.0)
    assert not mission.wants_flight()
    assert _step(mission, 0.1) is Drive.MOTORS_OFF and mission.mode == "grounded"
    assert mission.command("takeoff", None, START) == "takeoff"
    assert mission.wants_flight()
    assert _step(mission, 0.2) is Drive.TRACK and mission.mode == "taking_off"
    assert mission.command("takeoff", None, START) == "ignored takeoff in mode taking_off"


def test_goto_and_land_change_the_goal():
    mission = _mission()
    _fly_to_cruise(mission)
    assert mission.command("goto", (2.0, 2.0, 1.0), (1.5, 1.5, 1.0)).startswith("goto")
    assert mission.goal == (2.0, 2.0, 1.0) and not mission.goal_reached
    assert mission.command("land", None, (1.6, 1.4, 1.0)) == "land at (1.60, 1.40)"
    assert mission.goal == (1.6, 1.4, 0.0)
    assert mission.command("land", None, None) == "ignored land: no pose"
    assert mission.command("dance", None, START) == "ignored dance"


def test_estop_latches_and_failed_does_not_override_it():
    mission = _mission()
    _fly_to_cruise(mission)
    assert mission.command("estop", None, START) == "estop"
    assert _step(mission, 1.0, position=(1.5, 1.5, 1.0), reference_z=HEIGHT) is Drive.ESTOP
    assert mission.command("takeoff", None, START).startswith("ignored takeoff: estopped")
    mission.fail("link lost")
    assert mission.mode == "estopped"
    assert _step(mission, 2.0) is Drive.ESTOP


def test_failed_cuts_the_motors_for_good():
    mission = _mission()
    _fly_to_cruise(mission)
    mission.fail("link lost for good")
    assert (mission.mode, mission.detail) == ("failed", "link lost for good")
    assert _step(mission, 1.0, position=(1.5, 1.5, 1.0), reference_z=HEIGHT) is Drive.MOTORS_OFF
    assert mission.mode == "failed"


def test_stale_mocap_in_flight_holds_then_descends_then_lands_where_it_is_when_it_is_back():
    mission = _mission()
    _fly_to_cruise(mission)
    here = (2.0, 2.5, 1.0)
    assert _step(mission, 1.0, position=here, reference_z=HEIGHT, fresh=False) is Drive.HOLD_ONBOARD
    assert mission.mode == "holding"
    assert _step(mission, 1.9, position=here, reference_z=HEIGHT, fresh=False) is Drive.HOLD_ONBOARD
    assert _step(mission, 2.0, position=here, reference_z=HEIGHT, fresh=False) is Drive.DESCEND_ONBOARD
    assert _step(mission, 2.5, position=(2.0, 2.5, 0.6), reference_z=HEIGHT) is Drive.TRACK
    assert mission.mode == "landing" and mission.goal == (2.0, 2.5, 0.0)


def test_a_short_mocap_gap_resumes_the_flight():
    mission = _mission()
    _fly_to_cruise(mission)
    assert _step(mission, 1.0, position=(2.0, 2.0, 1.0), reference_z=HEIGHT, fresh=False) is Drive.HOLD_ONBOARD
    assert _step(mission, 1.5, position=(2.0, 2.0, 1.0), reference_z=HEIGHT) is Drive.TRACK
    assert mission.mode == "flying" and mission.goal == GOAL


def test_landing_next_to_a_blocked_pad_says_so():
    mission = _mission()
    _fly_to_cruise(mission)
    mission.land_near((3.0, 3.0))
    assert _step(mission, 5.0, position=(3.0, 3.0, 0.8), reference_z=0.5) is Drive.TRACK
    assert mission.mode == "landing"
    assert _step(mission, 5.5, position=(3.05, 3.0, 0.02), reference_z=0.0) is Drive.MOTORS_OFF
    assert mission.mode == "landed" and not mission.goal_reached
    assert mission.detail.startswith(LANDED_NEAR_GOAL)


def test_a_take_off_after_a_blind_landing_is_not_taken_for_a_landing():
    # The router-restart test (2026-12-21): landed blind, mocap back, resumed; the first tick of the
    # take-off (drone on the floor, reference still there) read as a landing, "landed on the ground",
    # which the launcher counts as finished, and the run ended with both robots away from their goals.
    mission = _mission()
    _fly_to_cruise(mission)
    assert _step(mission, 1.0, position=(2.0, 2.0, 1.0), reference_z=HEIGHT, fresh=False) is Drive.HOLD_ONBOARD
    assert _step(mission, 2.1, position=None, reference_z=HEIGHT, fresh=False) is Drive.DESCEND_ONBOARD
    mission.onboard_descent_done()
    assert mission.mode == "grounded"
    now = 3.0
    while mission.mode == "grounded" and now < 10.0:  # mocap back: it waits resume_after_s, then takes off
        _step(mission, now, position=(2.0, 2.0, 0.0), reference_z=0.0)
        now += 0.1
    assert mission.mode == "taking_off"
    _step(mission, now, position=(2.0, 2.0, 0.0), reference_z=0.0)  # the take-off's first tick
    assert mission.mode == "taking_off", mission.events[-3:]
