"""Named scenarios: priorities and plan age, take-off and landing, escapes, failures, replanning loops."""

from __future__ import annotations

import numpy as np
import pytest

from scaffold_agents.robot.planner.checker import check_plan
from scaffold_agents.robot.planner.outcome import PlanOutcome
from scaffold_agents.robot.planner.planner import TrajectoryPlanner
from scaffold_agents.robot.planner.peer_model import possible_positions
from scaffold_agents.robot.planner.problem import PeerPlan, Plan
from scaffold_agents.robot.planner.trajectory import Trajectory
from tests.robot.planner import scenes as S

T = S.T0
HALF = S.TEB + S.RADIUS


def gap_to(trajectory, other, t0, t1, dt=0.01) -> float:
    ts = np.arange(t0, t1, dt)
    return float(S.box_gap(trajectory.position_at(ts), HALF, other.position_at(ts), HALF).min())


# -- priorities and plan age ---------------------------------------------------------------


def crossing(age: float):
    """A higher-priority robot crossing the lower one's straight path just when it gets there."""
    made = T - age
    high = S.peer("high", 0, [made, made + 12.0], [(5.0, 0.6, 1.0), (5.0, 5.4, 1.0)], made_at=made)
    return high, S.request(T, (3.25, 3.25, 1.0), (8.75, 3.25, 1.0), priority=1, peers=(high,))


def test_lower_priority_waits_or_detours_and_the_detour_grows_with_plan_age():
    cfg = S.config((10.0, 6.0, 3.0))
    planner = TrajectoryPlanner(cfg)
    straight = planner.plan(S.request(T, (3.25, 3.25, 1.0), (8.75, 3.25, 1.0), priority=1))
    assert straight.ok and np.allclose(straight.plan.trajectory.positions[:, 1], 3.25)
    gaps, deviations, arrivals = [], [], []
    for age in (0.0, 0.3, 0.6, 0.9, 1.2, 1.45):
        high, req = crossing(age)
        result = planner.plan(req)
        assert result.ok, result.reason
        assert not check_plan(req, result.plan, cfg)
        tr = result.plan.trajectory
        gap = gap_to(tr, high.trajectory, T, tr.end_time + 1.0)
        # beyond the commitment the tube is inflated by v * age: the gap to the nominal plan covers it
        assert gap >= 0.4 * age + cfg.clearance_m - 1e-6
        gaps.append(gap)
        deviations.append(float(np.abs(tr.positions[:, 1] - 3.25).max()))
        arrivals.append(tr.end_time - T)
    assert deviations[0] > 0.0  # it does not fly straight through
    assert all(b >= a - 1e-9 for a, b in zip(gaps, gaps[1:])), gaps
    assert gaps[-1] > gaps[0] + 0.4
    assert all(b >= a - 1e-9 for a, b in zip(arrivals, arrivals[1:])), arrivals
    assert arrivals[-1] > arrivals[0]


def test_higher_priority_ignores_the_lower_ones_uncommitted_remainder():
    cfg = S.config((10.0, 6.0, 3.0))
    planner = TrajectoryPlanner(cfg)
    made = T
    low = S.peer("low", 3, [made, made + 12.0], [(5.0, 0.6, 1.0), (5.0, 5.4, 1.0)], made_at=made)
    result = planner.plan(S.request(T, (3.25, 3.25, 1.0), (8.75, 3.25, 1.0), priority=1, peers=(low,)))
    assert result.ok
    assert np.allclose(result.plan.trajectory.positions[:, 1], 3.25)  # straight: it is the other's job to avoid


def test_a_lower_priority_commitment_is_still_respected():
    cfg = S.config((10.0, 6.0, 3.0))
    planner = TrajectoryPlanner(cfg)
    # the low-priority robot sits right in front of us, committed for 0.6 s
    low = S.peer("low", 3, [T, T + 0.6, T + 10.0], [(3.9, 3.25, 1.0), (3.9, 3.25, 1.0), (3.9, 0.6, 1.0)], made_at=T)
    req = S.request(T, (3.25, 3.25, 1.0), (8.75, 3.25, 1.0), priority=1, peers=(low,))
    result = planner.plan(req)
    assert result.ok
    assert not check_plan(req, result.plan, cfg)
    committed = result.plan.trajectory
    assert gap_to(committed, low.trajectory, T, result.plan.committed_until) > 0.0


# -- the whole flight ------------------------------------------------------------------------


def test_take_off_and_landing_are_part_of_the_plan():
    cfg = S.config((8.0, 6.0, 3.0), obstacles=(((3.5, 1.5, 0.0), (4.5, 6.0, 3.0)),))
    result = TrajectoryPlanner(cfg).plan(S.request(T, (1.0, 3.0, 0.0), (7.0, 3.2, 0.0)))
    assert result.ok
    tr = result.plan.trajectory
    assert np.allclose(tr.positions[0], [1.0, 3.0, 0.0]) and np.allclose(tr.positions[-1], [7.0, 3.2, 0.0])
    # vertical on both pads: nothing moves sideways while the box is within reach of the floor
    low = tr.positions[:, 2] < S.TEB[2] + S.RADIUS + cfg.clearance_m
    assert np.all((np.abs(tr.positions[low, :2] - [1.0, 3.0]).max(axis=1) < 1e-9)
                  | (np.abs(tr.positions[low, :2] - [7.0, 3.2]).max(axis=1) < 1e-9))
    assert tr.positions[:, 2].max() == pytest.approx(cfg.flight_height_m)
    assert not check_plan(S.request(T, (1.0, 3.0, 0.0), (7.0, 3.2, 0.0)), result.plan, cfg)


@pytest.mark.parametrize("z_levels", [1, 3, 5, 9])
def test_more_flight_levels_fly_over_a_low_wall(z_levels):
    cfg = S.config((8.0, 6.0, 3.0), obstacles=(((3.5, 0.0, 0.0), (4.5, 6.0, 0.8)),), z_levels=z_levels)
    req = S.request(T, (1.0, 3.0, 0.0), (7.0, 3.0, 0.0))
    result = TrajectoryPlanner(cfg).plan(req)
    if z_levels == 1:  # at 1 m the box (0.32 m below the reference) cannot clear 0.8 m
        assert result.status == "failed" and result.outcome is PlanOutcome.GOAL_UNREACHABLE
    else:
        assert result.ok, result.reason
        assert not check_plan(req, result.plan, cfg)
        assert result.plan.trajectory.positions[:, 2].max() >= 0.8 + 0.32


def test_a_peer_taking_off_under_our_path_is_seen():
    cfg = S.config((8.0, 6.0, 3.0))
    planner = TrajectoryPlanner(cfg)
    climbing = S.peer("up", 0, [T, T + 2.5, T + 5.0, T + 30.0], [(4.0, 3.0, 0.0), (4.0, 3.0, 1.0), (4.0, 3.0, 1.0), (4.0, 3.0, 1.0)])
    req = S.request(T, (1.25, 3.25, 1.0), (6.75, 3.25, 1.0), priority=1, peers=(climbing,))
    result = planner.plan(req)
    assert result.ok and not check_plan(req, result.plan, cfg)
    assert np.abs(result.plan.trajectory.positions[:, 1] - 3.25).max() > 0.3  # it goes around


# -- humans ----------------------------------------------------------------------------------


@pytest.mark.parametrize("walk", [0.5, 1.2])
def test_human_walking_at_a_hovering_drone_gets_the_least_risk_escape(walk):
    cfg = S.config((8.0, 6.0, 3.0))
    planner = TrajectoryPlanner(cfg)
    # hovering at (4, 3); a human 0.4 m away walks straight at it
    walker = S.Walker((3.6, 3.0), (walk, 0.0), T, sigma=0.25)
    risk = S.WalkerRisk([walker])
    standing = S.WalkerRisk([S.Walker(walker.start, (0.0, 0.0), T, sigma=walker.sigma)])
    hold = S.request(T, (4.0, 3.0, 1.0), (4.0, 3.0, 1.0), risk=risk)
    result = planner.plan(hold)
    assert result.status == "escape" and result.relaxed == ("humans",), result.reason
    assert not check_plan(hold, result.plan, cfg, check_humans=False)
    assert result.max_risk > cfg.p_th  # honest: it says it could not stay below P_th

    ts = np.arange(T, T + cfg.human_horizon_s, 0.02)
    fp = HALF[:2] + cfg.human_radius_m

    def exposure(path: np.ndarray) -> float:
        """The escape's cost: the human walks on as predicted, or stands where they are now.

        With the planner's footprints: grown by how far robot and human can move in one
        risk slice (human_window), a standing human only by the robot's part.
        """
        step = cfg.human_check_step_s
        walks_on = risk(path[:, :2], ts, fp + (cfg.human_speed_mps + 0.4) * step)
        stands = standing(path[:, :2], ts, fp + 0.4 * step)
        return float(np.maximum(np.maximum(walks_on, stands) - cfg.p_th, 0).sum() * 0.02)

    stay = exposure(np.tile([4.0, 3.0, 1.0], (ts.size, 1)))
    escape = exposure(result.plan.trajectory.position_at(ts))
    assert escape < 0.75 * stay
    # and no straight dash in one of the 8 directions does better
    for direction in [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)]:
        dash = np.array([4.0, 3.0, 1.0]) + 0.4 * np.outer(ts - T, [*direction, 0])
        assert escape <= exposure(dash) + 1e-3


@pytest.mark.parametrize("mirror", [(1, 1), (1, -1), (-1, 1), (-1, -1)])
def test_an_escape_does_not_bet_on_a_person_walking_on(mirror):
    """A person predicted to walk past the drone may stop instead: the escape keeps off where they stand.

    Under the walking prediction alone the least exposure is to slip in behind the
    person, through the spot they stand on now (0.28 m from it, against 0.76 m at the start).
    """
    sx, sy = mirror
    cfg = S.config((8.0, 6.0, 3.0))
    planner = TrajectoryPlanner(cfg)
    spot = np.array([4.0 - 0.3 * sx, 3.0 - 0.7 * sy])
    risk = S.WalkerRisk([S.Walker(tuple(spot), (0.4 * sx, 1.1 * sy), T, sigma=0.3)])
    req = S.request(T, (4.0, 3.0, 1.0), (4.0, 3.0, 1.0), risk=risk)
    result = planner.plan(req)
    assert result.status == "escape" and result.relaxed == ("humans",), result.reason
    ts = np.arange(T, T + cfg.human_horizon_s, 0.02)
    distance = np.linalg.norm(result.plan.trajectory.position_at(ts)[:, :2] - spot, axis=1)
    assert distance.min() >= distance[0] - 0.1, (distance[0], distance.min())


def test_never_pushed_into_a_human_to_make_room_for_a_higher_priority_plan():
    """Cornered by the wall, a standing human and a higher-priority robot sweeping through."""
    cfg = S.config((8.0, 6.0, 3.0))
    planner = TrajectoryPlanner(cfg)
    risk = S.WalkerRisk([S.Walker((5.5, 1.2), (0.0, 0.0), T, sigma=0.3)])
    high = S.peer("high", 0, [T, T + 10.0], [(3.25, 1.25, 1.0), (7.25, 1.25, 1.0)])
    req = S.request(T, (4.25, 0.75, 1.0), (1.25, 0.75, 1.0), priority=1, peers=(high,), risk=risk)
    result = planner.plan(req)
    assert result.status == "escape" and result.relaxed == ("priority",), result.reason
    assert result.max_risk <= cfg.p_th
    # humans and every hard rule hold; only the higher-priority tube is crossed
    assert not check_plan(req, result.plan, cfg, check_priority=False)
    assert result.plan.trajectory.positions[:, 0].max() <= 4.25 + 1e-9  # it does not back into the human
    # the same scene without the human: the robot gets out of the way as STP asks
    polite = planner.plan(S.request(T, (4.25, 0.75, 1.0), (1.25, 0.75, 1.0), priority=1, peers=(high,)))
    assert polite.ok


def test_an_escape_next_to_a_higher_priority_route_holds_where_that_route_comes_last():
    """Every node the window reaches lies on a higher-priority plan's later sweeps (a robot beside
    a corridor another one plans to pass): no hover is free forever, so the escape holds where the
    sweeps come last instead of failing into a hold in place (corridor seed 0: 15 s at a mouth)."""
    cfg = S.config((8.0, 6.0, 3.0))
    planner = TrajectoryPlanner(cfg)
    sweeps = [(1.0, 1.0, 1.0), (1.0, 1.0, 1.0), (2.5, 2.2, 1.0), (5.5, 2.2, 1.0), (5.5, 3.0, 1.0),
              (2.5, 3.0, 1.0), (2.5, 3.8, 1.0), (5.5, 3.8, 1.0), (7.5, 3.0, 1.0)]
    times = [T, T + 6.0, T + 10.0, T + 17.5, T + 19.5, T + 27.0, T + 29.0, T + 36.5, T + 41.5]
    high = S.peer("high", 0, times, sweeps)
    walker = S.Walker((3.6, 3.0), (0.5, 0.0), T, sigma=0.25)  # walks at the hovering robot
    req = S.request(T, (4.0, 3.0, 1.0), (7.5, 3.0, 1.0), priority=1, peers=(high,), risk=S.WalkerRisk([walker]))
    result = planner.plan(req)
    assert result.status == "escape" and result.relaxed == ("humans", "priority"), result.reason
    assert "clear of peers' plans" in result.reason, result.reason
    # every hard rule holds; the higher-priority plan is crossed only after the hold's promise
    assert not check_plan(req, result.plan, cfg, check_humans=False, check_priority=False)
    trajectory = result.plan.trajectory
    end, t_end = trajectory.positions[-1], trajectory.times[-1]
    ts = np.arange(t_end, times[-1] + 5.0, 0.05)
    clear = S.box_gap(np.tile(end, (ts.size, 1)), HALF, high.trajectory.position_at(ts), HALF) > 0
    first_crossed = ts[np.argmin(clear)] if not clear.all() else np.inf
    # clear for the promised time (4 s at least); at the start (4, 3) the second sweep arrives ~T + 22 s
    promised = float(result.reason.split("for ")[-1].split(" s")[0])
    assert first_crossed - t_end >= promised - 0.05, (first_crossed - t_end, promised)


def test_human_crossing_makes_the_plan_wait_or_swerve_below_p_th():
    cfg = S.config((8.0, 6.0, 3.0))
    planner = TrajectoryPlanner(cfg)
    walker = S.Walker((3.0, 0.0), (0.0, 1.2), T, sigma=0.3)
    req = S.request(T, (2.25, 3.25, 1.0), (6.75, 3.25, 1.0), risk=S.WalkerRisk([walker]))
    result = planner.plan(req)
    assert result.ok, result.reason
    assert result.max_risk <= cfg.p_th
    assert not check_plan(req, result.plan, cfg)


def test_a_human_standing_by_the_way_is_gone_around_not_waited_out():
    """Past the window humans are held where they were last predicted: no 'wait until the window passed'."""
    cfg = S.config((10.0, 6.0, 3.0))
    planner = TrajectoryPlanner(cfg)
    risk = S.WalkerRisk([S.Walker((5.0, 3.2), (0.0, 0.0), T, sigma=0.3)])
    goal = (8.75, 3.25, 1.0)
    plan, t = None, T
    for _ in range(300):
        req = S.request(t, (1.25, 3.25, 1.0), goal, risk=risk, previous=plan)
        result = planner.plan(req)
        assert result.ok, result.reason
        assert not check_plan(req, result.plan, cfg)
        plan = result.plan
        if np.allclose(plan.trajectory.position_at(t), goal):
            break
        t = round(t + 0.1, 9)
    assert np.allclose(plan.trajectory.position_at(t), goal), "never got past the human"
    assert t - T < 25.0


def test_a_person_at_the_goal_is_assumed_to_move_on_and_nobody_else():
    """When only assuming that people move on reaches the goal, assume it of those at the goal: the way
    there still goes round a person standing by it (corridor seed 0 of the scene family: the plan ran
    straight through people waiting for the drone to leave a corridor, and it hovered in its mouth)."""
    cfg = S.config((10.0, 6.0, 3.0))
    planner = TrajectoryPlanner(cfg)
    goal, by_the_way = (8.75, 3.25, 1.0), (5.0, 3.25)
    walkers = [S.Walker(goal[:2], (0.0, 0.0), T, sigma=0.2), S.Walker(by_the_way, (0.0, 0.0), T, sigma=0.2)]
    risk = S.WalkerRisk(walkers)
    req = S.request(T, (1.25, 3.25, 1.0), goal, risk=risk, per_human=risk.per_human)
    result = planner.plan(req)
    assert result.ok and result.outcome is PlanOutcome.ASSUMING_MOVE_ON, result.reason
    assert not check_plan(req, result.plan, cfg)
    times = np.arange(T, result.plan.trajectory.end_time, 0.05)
    path = result.plan.trajectory.position_at(times)[:, :2]
    assert np.linalg.norm(path - by_the_way, axis=1).min() > 1.0  # round the person by the way
    assert np.allclose(result.plan.trajectory.positions[-1], goal)
    # Without the per-human risk nobody can be told apart: everybody is assumed to move on.
    blind = planner.plan(S.request(T, (1.25, 3.25, 1.0), goal, risk=risk))
    blind_path = blind.plan.trajectory.position_at(times)[:, :2]
    assert blind.outcome is PlanOutcome.ASSUMING_MOVE_ON
    assert np.linalg.norm(blind_path - by_the_way, axis=1).min() < 0.5


# -- failing cleanly ----------------------------------------------------------------------


def ring(cx: float, cy: float, inner: float, wall: float = 0.3) -> tuple:
    return (
        ((cx - inner - wall, cy - inner - wall, 0.0), (cx + inner + wall, cy - inner, 3.0)),
        ((cx - inner - wall, cy + inner, 0.0), (cx + inner + wall, cy + inner + wall, 3.0)),
        ((cx - inner - wall, cy - inner, 0.0), (cx - inner, cy + inner, 3.0)),
        ((cx + inner, cy - inner, 0.0), (cx + inner + wall, cy + inner, 3.0)),
    )


def test_enclosed_goal_fails_cleanly_and_fast():
    cfg = S.config((10.0, 8.0, 3.0), obstacles=ring(7.0, 4.0, 1.0))
    planner = TrajectoryPlanner(cfg)
    req = S.request(T, (1.0, 1.0, 0.0), (7.0, 4.0, 0.0))
    result = planner.plan(req)
    assert result.status == "failed" and result.outcome is PlanOutcome.GOAL_UNREACHABLE
    assert result.stats.steps == 0
    hold = result.plan.trajectory
    assert np.allclose(hold.position_at(T + 100.0), [1.0, 1.0, 0.0])  # rule 5: stay where the promise ends
    # the same ring with a door is fine
    door = list(ring(7.0, 4.0, 1.0))
    door[2] = ((5.7, 2.7, 0.0), (6.0, 3.4, 3.0))
    ok = TrajectoryPlanner(S.config((10.0, 8.0, 3.0), obstacles=tuple(door))).plan(req)
    assert ok.ok, ok.reason


def test_enclosed_by_a_peer_hovering_on_the_goal_forever():
    cfg = S.config((8.0, 6.0, 3.0))
    parked = S.peer("parked", 0, [T, T + 5.0], [(6.0, 3.0, 1.0), (6.0, 3.0, 1.0)])
    result = TrajectoryPlanner(cfg).plan(S.request(T, (1.0, 3.0, 1.0), (6.0, 3.0, 1.0), priority=1, peers=(parked,)))
    assert result.status == "failed" and result.outcome is PlanOutcome.GOAL_UNREACHABLE


def test_two_holding_robots_renew_their_promises_and_neither_grows_over_the_other():
    # Both hover 0.8 m apart and neither can reach its goal (each is enclosed), so each cycle
    # each one fails and holds. Their last promises ended 2.4 s ago (both planners stalled), so
    # each sees the other's possible positions grown by 1 m. Had a hold renewed its promise
    # only when it was clear of those sets, neither would ever renew, both sets would keep
    # growing, and neither robot could move again (start_blocked_by_peer): the mutual hold
    # traced in the eval room (docs/results.md).
    cfg = S.config((10.0, 6.0, 3.0), obstacles=ring(2.0, 3.0, 0.4) + ring(8.0, 3.0, 0.4))
    planner = TrajectoryPlanner(cfg)
    starts = {"a": (4.6, 3.0, 1.0), "b": (5.4, 3.0, 1.0)}
    priority = {"a": 0, "b": 1}
    enclosed = {"a": (2.0, 3.0, 1.0), "b": (8.0, 3.0, 1.0)}
    plans = {r: Plan(Trajectory.hover(T - 3.0, np.array(p)), made_at=T - 3.0, committed_until=T - 2.4)
             for r, p in starts.items()}
    t = T
    for cycle in range(80):  # 8 s of planning cycles
        t = round(t + 0.1, 9)
        for robot, other in (("a", "b"), ("b", "a")):
            peer = S.as_peer(other, priority[other], plans[other])
            result = planner.plan(S.request(t, (0, 0, 0), enclosed[robot], priority=priority[robot],
                                            peers=(peer,), previous=plans[robot]))
            assert result.status == "failed"
            if cycle >= 1:  # once both renewed, each is clear of the other's set
                assert result.outcome is PlanOutcome.GOAL_UNREACHABLE, (cycle, robot, result.reason)
            assert result.plan.committed_until == pytest.approx(t + cfg.commit_horizon_s, abs=1e-6)
            # the renewed promise is inside what the peers already had to avoid
            taus = np.linspace(t, t + 5.0, 51)
            old, new = (_reach(S.as_peer(robot, 0, plan), cfg, taus) for plan in (plans[robot], result.plan))
            assert (new[0] >= old[0] - 1e-9).all() and (new[1] <= old[1] + 1e-9).all()
            plans[robot] = result.plan
    # b can still leave: a's set did not grow over it
    free = planner.plan(S.request(t, (0, 0, 0), (5.4, 1.0, 1.0), priority=1,
                                  peers=(S.as_peer("a", 0, plans["a"]),), previous=plans["b"]))
    assert free.ok, free.reason


def test_two_robots_holding_inside_each_others_grown_sets_get_free_and_stay_apart():
    # Plans arrive 0.4 s late. a and b hover 0.68 m apart (their boxes need 0.62 m), each
    # renewing its hold every cycle, so each sees the other's possible positions grown by
    # 0.12 m over its own splice point: neither can plan (start_blocked_by_peer), forever
    # (the scene family's open room, seed 0 at 300 ms: three robots for 40 s). The lower-ranked
    # b holds with a longer promise; a sees a set that does not grow and leaves, then b.
    cfg = S.config((10.0, 6.0, 3.0))
    planner = TrajectoryPlanner(cfg)
    starts = {"a": (4.6, 3.0, 1.0), "b": (5.28, 3.0, 1.0)}
    goals = {"a": (1.0, 3.0, 1.0), "b": (9.0, 3.0, 1.0)}
    priority = {"a": 0, "b": 1}
    lag = 4  # cycles a plan takes to arrive
    sent = {r: [Plan(Trajectory.hover(T - 0.1 * k, np.array(p)), made_at=T - 0.1 * k,
                     committed_until=T - 0.1 * k + cfg.commit_horizon_s) for k in range(lag, 0, -1)]
            for r, p in starts.items()}
    t, first = T, {}
    for cycle in range(40):
        t = round(t + 0.1, 9)
        results = {}
        for robot, other in (("a", "b"), ("b", "a")):
            peer = S.as_peer(other, priority[other], sent[other][-lag])
            here = tuple(sent[robot][-1].trajectory.position_at(t))
            results[robot] = planner.plan(S.request(t, here, goals[robot], priority=priority[robot], peers=(peer,),
                                                    previous=sent[robot][-1]))
        if cycle == 0:
            assert {r: res.outcome for r, res in results.items()} == {"a": PlanOutcome.START_BLOCKED_BY_PEER,
                                                                       "b": PlanOutcome.START_BLOCKED_BY_PEER}
            hold = cfg.commit_horizon_s + cfg.delay_bound_s + 1 / cfg.planning_rate_hz
            assert results["b"].plan.committed_until == pytest.approx(t + hold, abs=1e-6)
            assert results["a"].plan.committed_until == pytest.approx(t + cfg.commit_horizon_s, abs=1e-6)
        for robot, result in results.items():
            sent[robot].append(result.plan)
            if result.ok and robot not in first:
                first[robot] = cycle
    assert first["a"] <= lag + 1 and first["b"] < 20, first
    # what each robot flew (its latest plan at every instant) keeps the boxes apart
    taus = np.arange(T, t, 0.01)
    flown = {r: np.array([next(p for p in reversed(sent[r]) if p.made_at <= tau).trajectory.position_at(tau)
                          for tau in taus]) for r in sent}
    assert S.box_gap(flown["a"], S.TEB + S.RADIUS, flown["b"], S.TEB + S.RADIUS).min() >= 0
    assert np.linalg.norm(flown["a"][-1] - flown["b"][-1]) > 1.5  # both on their way


def _reach(peer: PeerPlan, cfg, taus: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A peer's possible positions X_j(tau) as corners (lo, hi) at each tau."""
    times, lo, hi = possible_positions(peer, cfg.clock_skew_bound_s, float(taus[-1]))
    return (np.stack([np.interp(taus, times, lo[:, a]) for a in range(3)], axis=-1),
            np.stack([np.interp(taus, times, hi[:, a]) for a in range(3)], axis=-1))


@pytest.mark.parametrize(
    "change, outcome",
    [
        (dict(start=(np.nan, 1.0, 1.0)), PlanOutcome.BAD_REQUEST),
        (dict(goal=(30.0, 1.0, 0.0)), PlanOutcome.GOAL_OUTSIDE_ARENA),
        (dict(goal=(4.0, 3.0, 0.0)), PlanOutcome.GOAL_IN_STATIC_OBSTACLE),
        (dict(start=(4.0, 3.0, 1.0)), PlanOutcome.START_IN_STATIC_OBSTACLE),
        (dict(speed=0.0), PlanOutcome.BAD_REQUEST),
        (dict(teb=np.array([0.1, -1.0, 0.1])), PlanOutcome.BAD_REQUEST),
        (dict(risk=lambda xy, t, hw: 1 / 0), PlanOutcome.RISK_ERROR),
        (dict(risk=lambda xy, t, hw: np.zeros(3)), PlanOutcome.RISK_ERROR),
    ],
)
def test_bad_scenes_fail_with_a_reason_and_never_raise(change, outcome):
    cfg = S.config((8.0, 6.0, 3.0), obstacles=(((3.5, 2.5, 0.0), (4.5, 3.5, 3.0)),))
    args = dict(start=(1.0, 1.0, 1.0), goal=(7.0, 5.0, 1.0))
    args.update(change)
    start, goal = args.pop("start"), args.pop("goal")
    result = TrajectoryPlanner(cfg).plan(S.request(T, start, goal, **args))
    assert result.status == "failed"
    assert result.outcome is outcome and result.reason.startswith(outcome.value), result.reason


def test_a_malformed_peer_plan_fails_safe():
    cfg = S.config((8.0, 6.0, 3.0))
    good = S.peer("p", 0, [T, T + 5.0], [(6.0, 3.0, 1.0), (6.0, 4.0, 1.0)])
    bad = PeerPlan("p", 0, good.trajectory, np.array([0.2, np.nan, 0.2]), 0.1, 0.4, T, T + 0.6)
    result = TrajectoryPlanner(cfg).plan(S.request(T, (1.0, 3.0, 1.0), (6.0, 1.0, 1.0), priority=1, peers=(bad,)))
    assert result.status == "failed" and result.outcome is PlanOutcome.BAD_PEER_PLAN


# -- gone peers ---------------------------------------------------------------------------------


def test_a_dead_peer_grows_and_is_kept_clear_of():
    cfg = S.config((10.0, 6.0, 3.0))
    planner = TrajectoryPlanner(cfg)
    dead = S.peer("dead", 5, [T - 1.0, T + 20.0], [(5.0, 3.0, 1.0), (9.0, 3.0, 1.0)], made_at=T - 1.0,
                  alive=False, max_growth_s=3.0)
    req = S.request(T, (1.25, 3.25, 1.0), (8.75, 3.25, 1.0), priority=1, peers=(dead,))
    result = planner.plan(req)
    assert result.ok, result.reason
    assert not check_plan(req, result.plan, cfg)
    # it never comes within the dead peer's whole grown set (3 s at 0.4 m/s around its committed trace)
    ts = np.arange(T, result.plan.trajectory.end_time + 1, 0.01)
    p = result.plan.trajectory.position_at(ts)
    assert (S.box_gap(p, HALF, np.array([5.0, 3.0, 1.0]), HALF + 1.2)).min() > 0
    # with uncapped growth it eventually covers everything: no plan, but a clean answer
    forever = S.peer("dead", 5, [T - 1.0, T + 20.0], [(5.0, 3.0, 1.0), (9.0, 3.0, 1.0)], made_at=T - 1.0, alive=False)
    stuck = planner.plan(S.request(T, (1.25, 3.25, 1.0), (8.75, 3.25, 1.0), priority=1, peers=(forever,)))
    assert stuck.status == "failed" and stuck.outcome is PlanOutcome.GOAL_UNREACHABLE


# -- replanning loops ------------------------------------------------------------------------


def arrival(plan, goal) -> float:
    at = np.nonzero(np.abs(plan.trajectory.positions - goal).max(axis=1) < 1e-9)[0]
    return float(plan.trajectory.times[at[0]])


def test_replanning_every_cycle_keeps_the_commitment_and_the_pace():
    cfg = S.config((10.0, 8.0, 3.0), obstacles=(((4.0, 2.5, 0.0), (5.0, 6.0, 3.0)),))
    planner = TrajectoryPlanner(cfg)
    goal = (9.0, 7.0, 0.0)
    first = planner.plan(S.request(T, (1.0, 1.0, 0.0), goal))
    assert first.ok
    plan = first.plan
    arrivals = []
    t = T
    while t < first.plan.trajectory.end_time + 1.0:
        t = round(t + 0.1, 9)
        req = S.request(t, (0, 0, 0), goal, previous=plan)
        result = planner.plan(req)
        assert result.ok, result.reason
        violations = check_plan(req, result.plan, cfg)
        assert not violations, violations
        assert result.plan.committed_until == pytest.approx(t + cfg.commit_horizon_s, abs=1e-6)
        plan = result.plan
        arrivals.append(arrival(result.plan, goal))
    # a plan every 0.1 s never slows the robot down: it lands when the first plan said
    assert np.allclose(arrivals, arrival(first.plan, goal), atol=1e-6)
    assert np.allclose(plan.trajectory.final_position, goal)
    assert len(plan.trajectory) == 1  # landed: one state, held


def fly_fleet(robots, cfg, delay_s: float, cycle_s: float = 0.1, duration_s: float = 60.0):
    """Every robot plans each cycle from what it has received; plans arrive delay_s late.

    Returns the flown references as (times, positions (R, N, 3)) and the statuses seen.
    """
    planners = [TrajectoryPlanner(cfg) for _ in robots]
    flying = [None] * len(robots)
    outbox: list[tuple[float, int, object]] = []
    inbox: list[dict[int, object]] = [dict() for _ in robots]
    flown_t: list[float] = []
    flown: list[list[np.ndarray]] = [[] for _ in robots]
    statuses = []
    t = T
    while t < T + duration_s:
        for when, sender, plan in list(outbox):
            if when <= t + 1e-9:
                for r in range(len(robots)):
                    if r != sender:
                        inbox[r][sender] = plan
                outbox.remove((when, sender, plan))
        for r, (start, goal, priority) in enumerate(robots):
            peers = tuple(S.as_peer(f"r{s}", robots[s][2], p) for s, p in inbox[r].items())
            result = planners[r].plan(S.request(t, start, goal, priority=priority, peers=peers, previous=flying[r]))
            statuses.append(result.status)
            flying[r] = result.plan
            outbox.append((t + delay_s, r, result.plan))
        for k in range(10):  # dense references over this cycle
            tau = t + k * cycle_s / 10
            flown_t.append(tau)
            for r in range(len(robots)):
                flown[r].append(flying[r].trajectory.position_at(tau))
        if all(np.allclose(f.trajectory.position_at(t), g) for f, (_, g, _) in zip(flying, robots)):
            break
        t = round(t + cycle_s, 9)
    return np.array(flown_t), np.array(flown), statuses


@pytest.mark.parametrize("delay_s", [0.0, 0.4, 1.0])
def test_three_robots_crossing_under_delay_never_overlap(delay_s):
    cfg = S.config((10.0, 8.0, 3.0))
    robots = [
        ((1.0, 4.0, 0.0), (9.0, 4.0, 0.0), 0),
        ((9.0, 4.5, 0.0), (1.0, 3.5, 0.0), 1),
        ((5.0, 0.8, 0.0), (5.0, 7.2, 0.0), 2),
    ]
    times, flown, statuses = fly_fleet(robots, cfg, delay_s)
    for i in range(len(robots)):
        for j in range(i + 1, len(robots)):
            gap = S.box_gap(flown[i], HALF, flown[j], HALF)
            airborne = (flown[i][:, 2] > 0.05) | (flown[j][:, 2] > 0.05)
            assert gap[airborne].min() > 0.0, f"robots {i} and {j} overlap at delay {delay_s}"
    assert np.allclose(flown[:, -1], [g for _, g, _ in robots])  # everyone landed on their pad
