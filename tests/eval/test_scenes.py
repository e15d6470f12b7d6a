"""The scene family: generated fleets, the outcome rules, and one tiny bench run end to end."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import pytest

from scaffold_agents.bench import scenes as bench
from scaffold_agents.errors import UserError
from scaffold_agents.eval.outcomes import CAUSES, classify_timeout, episode_outcomes, stuck_stretches
from scaffold_agents.eval.scenes import KINDS, fleet_toml, generate, segments_cross
from scaffold_agents.record.report import RunScore, compute_metrics
from scaffold_agents.record.run_data import RunData, Truth
from scaffold_agents.runtime.config import Fleet, parse_fleet

SEEDS = range(25)
PASSAGE = {"two_rooms": ("wall_s", "wall_n"), "corridor": ("block_s", "block_n")}


def _xy(p) -> tuple[float, float]:
    return (float(p[0]), float(p[1]))


@pytest.mark.parametrize("kind", list(KINDS))
def test_every_kind_is_a_valid_fleet_drawn_from_its_seed(kind):
    fleets = [generate(kind, s) for s in SEEDS]
    for s, fleet in zip(SEEDS, fleets):
        assert Fleet.model_validate(fleet.model_dump()) == fleet
        assert generate(kind, s) == fleet  # the seed decides everything
        assert 3 <= len(fleet.robots) <= 6
        assert all(r.start[2] == 0.0 and r.goal[2] == 0.0 for r in fleet.robots)
        pads = [_xy(p) for r in fleet.robots for p in (r.start, r.goal)]
        assert min(math.dist(a, b) for i, a in enumerate(pads) for b in pads[i + 1:]) >= 1.2
        # People come in through the doors the predictor knows (or next to one).
        doors = [_xy(g) for g in fleet.prediction.goals]
        assert all(min(math.dist(_xy(h.start), d) for d in doors) <= 1.21 for h in fleet.humans if not h.companion)
    assert len({f.model_dump_json() for f in fleets}) == len(fleets)
    sizes = {f.arena.max for f in fleets}
    assert len(sizes) > len(fleets) // 2  # the room itself varies, not only who is in it


@pytest.mark.parametrize("kind", list(KINDS))
def test_robot_routes_cross_and_lead_through_the_passage(kind):
    for s in SEEDS:
        fleet = generate(kind, s)
        routes = [(_xy(r.start), _xy(r.goal)) for r in fleet.robots]
        for i, route in enumerate(routes):
            assert any(segments_cross(*route, *other) for j, other in enumerate(routes) if j != i), (s, i)
        if kind in PASSAGE:
            wall = next(o for o in fleet.obstacles if o.name == PASSAGE[kind][0])
            west = [r.start[0] < wall.min[0] < r.goal[0] for r in fleet.robots]
            east = [r.goal[0] < wall.min[0] < r.start[0] for r in fleet.robots]
            assert all(a or b for a, b in zip(west, east)) and any(west) and any(east), s


def test_segments_cross():
    assert segments_cross((0, 0), (2, 2), (0, 2), (2, 0))
    assert not segments_cross((0, 0), (1, 1), (2, 0), (3, 1))
    assert not segments_cross((0, 0), (2, 0), (0, 1), (2, 1))


def test_the_doorway_and_the_corridor_have_their_own_geometry():
    for s in SEEDS:
        rooms = generate("two_rooms", s)
        south, north = (next(o for o in rooms.obstacles if o.name == n) for n in PASSAGE["two_rooms"])
        assert 1.2 - 1e-9 <= north.min[1] - south.max[1] <= 1.6 + 1e-9
        doorway = ((south.min[0] + south.max[0]) / 2, (south.max[1] + north.min[1]) / 2)
        assert min(math.dist(doorway, _xy(g)) for g in rooms.prediction.goals) < 0.05  # a door people use
        plaza = generate("plaza", s)
        assert len(plaza.humans) >= 10 and 22 <= plaza.arena.max[0] <= 28 and 17 <= plaza.arena.max[1] <= 22


def _roles(fleet: Fleet) -> dict[str, list]:
    leaders = {h.companion for h in fleet.humans if h.companion}
    return {
        "stander": [h for h in fleet.humans if (h.wait_s and max(h.wait_s) > 0) or len(h.goals) == 1],
        "for_good": [h for h in fleet.humans if len(h.goals) == 1 and h.after_last_goal == "stop"],
        "runner": [h for h in fleet.humans if 2.0 <= h.speed_mps <= 3.0],
        "pair": [h for h in fleet.humans if h.id in leaders],
    }


def test_people_stand_run_and_walk_in_pairs_in_every_kind():
    for kind in KINDS:
        for_good = 0
        for s in SEEDS:
            fleet = generate(kind, s)
            roles = _roles(fleet)
            assert roles["stander"] and roles["runner"] and roles["pair"], (kind, s)
            assert all(h.after_last_goal == "stop" for h in roles["runner"])  # a run, not laps all episode
            for mate in (h for h in fleet.humans if h.companion):
                leader = next(h for h in fleet.humans if h.id == mate.companion)
                assert mate.goals == leader.goals and mate.speed_mps == leader.speed_mps
                assert math.dist(_xy(mate.start), _xy(leader.start)) <= 1.3
            for_good += len(roles["for_good"])
            if kind in PASSAGE:  # nobody stands for good where the robots must pass
                south, north = (next(o for o in fleet.obstacles if o.name == n) for n in PASSAGE[kind])
                for h in roles["for_good"]:
                    assert not south.min[0] - 0.7 <= h.goals[0][0] <= south.max[0] + 0.7, (kind, s, h.id)
        assert for_good > 0, kind


def test_a_written_scene_reads_back_as_the_same_fleet(tmp_path: Path):
    for kind in KINDS:
        assert parse_fleet(fleet_toml(generate(kind, 4))) == generate(kind, 4)
    out = tmp_path / "scene.toml"
    result = bench.write_fleet("corridor", "7", str(out))
    assert parse_fleet(out.read_text()) == generate("corridor", 7)
    assert result["robots"] == len(generate("corridor", 7).robots)
    assert out.read_text().startswith("# A generated corridor scene, seed 7")


def test_stuck_is_the_longest_stretch_without_half_a_metre_of_progress():
    t = np.arange(0.0, 30.0, 0.1)
    # 0.4 m/s toward the goal for 5 s, hover 10 s (blocked), then on to the goal.
    d = np.where(t < 5, 6.0 - 0.4 * t, np.where(t < 15, 4.0, np.maximum(4.0 - 0.4 * (t - 15), 0.0)))
    longest, since = stuck_stretches(t, d, np.ones(t.size, bool), arrive_m=0.3)
    assert 11.0 <= longest <= 11.5  # from the last step past 4.0 m (t ~ 5) to 3.5 m (t = 16.25)
    assert since is not None and since >= 24.0  # at the goal at the end: the open stretch is fresh
    # On the floor in the middle: the stretch ends with the flight.
    airborne = (t < 8) | (t > 12)
    assert stuck_stretches(t, d, airborne, 0.3)[0] < 5.0
    # Hovering next to a blocked pad, outside the arrival radius, to the end.
    flat = np.full(t.size, 0.8)
    longest, since = stuck_stretches(t, flat, np.ones(t.size, bool), 0.3)
    assert longest == pytest.approx(t[-1]) and since == 0.0
    assert stuck_stretches(t, np.full(t.size, 0.2), np.ones(t.size, bool), 0.3)[0] < 0.2  # at the goal


def _window(n: int = 50):
    return np.arange(n) * 0.1


def test_timeout_causes_on_constructed_cases():
    t = _window()
    here = np.zeros((t.size, 2))
    goal = (5.0, 0.0)
    none = np.zeros((t.size, 0, 2))
    far_person = np.full((t.size, 1, 2), 9.0)
    ok = [(float(x), "ok", "reached goal") for x in t[::5]]

    def person_at(x, y):
        return np.tile([[x, y]], (t.size, 1, 1)).astype(float)

    at_pad = np.tile([[4.8, 0.0]], (t.size, 1))
    assert classify_timeout(t, at_pad, goal, True, person_at(5.5, 0.2), none, ok) == "pad_blocked_by_person"
    # The same person, the robot far from its pad: not the pad but the way (when it made no progress).
    assert classify_timeout(t, here, goal, True, person_at(1.0, 0.3), none, ok) == "way_blocked_by_person"
    # Progress in the window, no pad blocked: it was still on its way when the timeout came.
    assert classify_timeout(t, here, goal, False, person_at(1.0, 0.3), none, ok) == "still_on_its_way"
    assert classify_timeout(t, here, goal, True, far_person, none, ok) == "other"
    peer = person_at(0.0, 0.6)
    assert classify_timeout(t, here, goal, True, far_person, peer, ok) == "boxed_in_by_peers"
    blocked = [(float(x), "failed", "start_blocked_by_peer") for x in t[::5]]
    assert classify_timeout(t, here, goal, True, far_person, person_at(8, 8), blocked) == "boxed_in_by_peers"
    failing = [(float(x), "failed", "goal_unreachable") for x in t[::5]]
    assert classify_timeout(t, here, goal, True, far_person, person_at(8, 8), failing) == "planner_failure"
    assert set(CAUSES) == {"pad_blocked_by_person", "way_blocked_by_person", "boxed_in_by_peers",
                           "planner_failure", "still_on_its_way", "other"}


def _flown_run(fleet: Fleet, ends: dict[int, np.ndarray], hover_after: set[int] = frozenset(),
               land_beside: set[int] = frozenset()) -> RunData:
    """8 s of truth at 50 Hz: every robot flies straight to its goal (or to ``ends[r]``) and lands,
    except robots in ``hover_after``: they fly on past that point by 1 m and hover there; robots in
    ``land_beside`` fly on by 1 m as well, then land there."""
    n, k = len(fleet.robots), 400
    t = 1000.0 + np.arange(k) / 50.0
    positions = np.zeros((k, n + len(fleet.humans), 3))
    motors = np.zeros((k, n + len(fleet.humans)), bool)
    steps = np.arange(k)
    for r, robot in enumerate(fleet.robots):
        start = np.array(robot.start[:2])
        end = ends.get(r, np.array(robot.goal[:2]))
        s = np.clip((steps - 50) / 250.0, 0.0, 1.0)[:, None]
        positions[:, r, :2] = start + s * (end - start)
        if r in hover_after or r in land_beside:
            on = np.clip((steps - 300) / 30.0, 0.0, 1.0)[:, None]
            positions[:, r, :2] += on * np.array([1.0, 0.0])
            if r in hover_after:
                positions[:, r, 2] = np.where(steps > 20, 1.0, 0.0)
                motors[:, r] = True
            else:
                positions[:, r, 2] = np.where((steps > 20) & (steps < 360), 1.0, 0.0)
                motors[:, r] = steps < 370
        else:
            positions[:, r, 2] = np.where((steps > 20) & (steps < 330), 1.0, 0.0)
            motors[:, r] = steps < 340
    for h, human in enumerate(fleet.humans):
        positions[:, n + h, :2] = human.start
    ids = [r.id for r in fleet.robots] + [h.id for h in fleet.humans]
    kinds = ["robot"] * n + ["human"] * len(fleet.humans)
    radii = np.array([r.body_radius_m for r in fleet.robots] + [h.radius_m for h in fleet.humans])
    truth = Truth(t, ids, kinds, positions, np.zeros_like(positions), radii, motors)
    return RunData(fleet=fleet, log_path=Path("constructed"), truth=truth, plans={}, statuses={}, poses={},
                   liveliness=[], recorder_stats=None, message_counts={}, first_log_time=t[0],
                   last_log_time=t[-1], truncated=False, problem="", unreadable=0)


def test_landed_near_its_goal_counts_as_home_from_ground_truth():
    fleet = generate("open", 1)
    n = len(fleet.robots)
    # Robot 0 lands 1 m short of its goal.
    run = _flown_run(fleet, {0: np.array(fleet.robots[0].goal[:2]) - np.array([1.0, 0.0])})
    metrics, score = compute_metrics(run)
    out = episode_outcomes(run, score, metrics, {}, "completed")
    assert out["robots_landed_near_goal"] == 1 and out["landed_near_goal"] == [fleet.robots[0].id]
    assert out["robots_home"] == n and out["timeout_causes"] == {}
    timed_out = episode_outcomes(run, RunScore(run), metrics, {}, "timeout")
    assert timed_out["timeout_causes"] == {}  # everyone home: nothing to explain


def test_a_robot_that_passed_over_its_pad_and_landed_beside_it_is_landed_near_and_home():
    # plaza seed 0 at 300 ms: cf1 arrived over its pad, the pad was blocked, it landed next to it.
    fleet = generate("open", 1)
    run = _flown_run(fleet, {}, land_beside={0})
    metrics, score = compute_metrics(run)
    robot = metrics["per_robot"][fleet.robots[0].id]
    assert robot["at_goal"] and robot["landed_near_goal"]
    out = episode_outcomes(run, score, metrics, {}, "completed")
    assert out["robots_home"] == len(fleet.robots) and out["landed_near_goal"] == [fleet.robots[0].id]


@pytest.mark.parametrize("short_m, near", [(1.52, True), (1.70, False)])
def test_a_spot_on_the_landing_radius_counts_within_the_arrival_allowance(short_m, near):
    # plaza seed 3 (2026-12-21): the robot picked a spot 1.50 m from its pad and stood 1.51 m from it.
    fleet = generate("open", 1)
    goal = np.array(fleet.robots[0].goal[:2])
    run = _flown_run(fleet, {0: goal - np.array([short_m, 0.0])})
    metrics, _ = compute_metrics(run)
    allowance = fleet.planner.landing_radius_m + fleet.planner.goal_tolerance_m  # no plans: no TEB
    assert (short_m <= allowance) == near
    assert metrics["per_robot"][fleet.robots[0].id]["landed_near_goal"] is near


def test_a_robot_that_flew_over_its_pad_and_did_not_land_there_is_not_home():
    # Arrival (at_goal) counts the first pass within the radius at any height; home is where it ends.
    fleet = generate("open", 1)
    n = len(fleet.robots)
    run = _flown_run(fleet, {}, hover_after={0})
    metrics, score = compute_metrics(run)
    assert metrics["per_robot"][fleet.robots[0].id]["at_goal"]
    out = episode_outcomes(run, score, metrics, {}, "timeout")
    assert out["robots_home"] == n - 1
    assert set(out["timeout_causes"]) == {fleet.robots[0].id}


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    return parser.parse_args(list(argv))


def test_bad_arguments_are_one_line_errors():
    for argv, words in ((("--kinds", "open,attic"), "attic"), (("--runs", "0"), "--runs"),
                        (("--delays", "0,x"), "--delays"), (("--delays", "-5"), "negative"),
                        (("--workers", "0"), "--workers"), (("--write-fleet", "cave", "1", "f.toml"), "cave"),
                        (("--write-fleet", "open", "one", "f.toml"), "SEED")):
        with pytest.raises(UserError, match=words):
            bench.run(_args(*argv))


@pytest.mark.slow
def test_one_tiny_bench_run_produces_every_field():
    result = bench.run(_args("--runs", "1", "--kinds", "open", "--delays", "0", "--workers", "1",
                             "--compute-ms", "5", "--seed", "4"))
    for key in ("kinds", "collision_free_pct", "success_pct", "stuck_s_p99", "delays_ms", "runs", "wall_time_s",
                "episodes_per_minute", "timeouts_by_cause"):
        assert key in result, key
    row = result["kinds"]["open"]
    for key in ("episodes", "collision_free_pct", "success_pct", "landed_near_goal_pct", "timeouts_by_cause",
                "stuck_s_p99", "time_to_goal_ratio", "by_delay"):
        assert key in row, key
    assert row["episodes"] == 1 and len(row["by_delay"]) == 1 and row["time_to_goal_ratio"] in ([1.0], [None])
    assert set(row["timeouts_by_cause"]) == set(CAUSES)
    assert row["stuck_s_p99"] is not None and row["stuck_s_p99"] >= 0
    assert result["delays_ms"] == [0.0] and result["runs"] == 1
