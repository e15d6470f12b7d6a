"""The crowd's behaviours: waiting, stopping, running, pairs, drones on the floor and in the air, doorways.

Each test runs a small room at the lab's human rate (50 Hz) and checks what
an observer of the people would: how long someone stood, how fast they went,
how far apart a pair walked, how close anyone came to a drone or a wall.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from scaffold_agents.runtime.config import parse_fleet
from scaffold_agents.sim.humans import Crowd, SimHuman, SocialForceParams

DT = 0.02
ROOM = ((0.0, 0.0), (20.0, 10.0))
# A wall across the room at x = 6 with a 1 m doorway, y in [4.5, 5.5].
DOOR_ROOM = ((0.0, 0.0), (12.0, 10.0))
DOOR_WALL = [((5.9, 0.0), (6.1, 4.5)), ((5.9, 5.5), (6.1, 10.0))]


def _run(crowd: Crowd, seconds: float, robots=None) -> np.ndarray:
    """(T, H, 2) positions after each step."""
    trail = []
    for _ in range(round(seconds / DT)):
        crowd.step(DT, robots)
        trail.append(crowd.positions.copy())
    return np.array(trail)


def _box_gap(points: np.ndarray, lo, hi) -> np.ndarray:
    return np.linalg.norm(points - np.clip(points, lo, hi), axis=-1)


def test_a_person_stands_at_a_goal_for_its_wait_then_walks_on():
    wait = 4.0
    crowd = Crowd([SimHuman("a", (1.0, 5.0), ((8.0, 5.0), (15.0, 5.0)), 1.2, wait_s=(wait, 0.0))], ROOM, seed=3)
    trail = _run(crowd, 20.0)[:, 0]
    near = np.flatnonzero(np.linalg.norm(trail - (8.0, 5.0), axis=1) < SocialForceParams().goal_tolerance_m)
    arrived, left = near[0] * DT, near[-1] * DT
    # Entering and leaving the tolerance circle take a few tenths of a second on top of the wait.
    assert wait <= left - arrived <= wait + 1.0
    speed = np.linalg.norm(np.diff(trail, axis=0), axis=1) / DT
    standing = speed[near[0] + round(1.5 / DT): near[0] + round((wait - 0.5) / DT)]
    assert standing.max() < 0.15
    assert crowd.at_goal[0] and np.linalg.norm(trail[-1] - (15.0, 5.0)) < 0.35


def test_stop_after_the_last_goal_keeps_them_there_and_a_push_does_not_move_them_off():
    # "a" arrives and stands at (6, 5); "b" then walks along the same line straight through that spot.
    crowd = Crowd([SimHuman("a", (2.0, 5.0), ((6.0, 5.0),), 1.2),
                   SimHuman("b", (0.5, 5.05), ((11.5, 5.0),), 1.2)], ((0.0, 0.0), (12.0, 10.0)), seed=1)
    trail = _run(crowd, 30.0)
    off_spot = np.linalg.norm(trail[:, 0] - (6.0, 5.0), axis=1)
    arrived = np.argmax(off_spot < 0.3)
    assert crowd.at_goal.all()
    assert off_spot[arrived:].max() > 0.15  # stepped aside for b...
    assert off_spot[-1] < 0.2 and off_spot[-round(5.0 / DT):].max() < 0.25  # ...and went back, to stay
    gap = np.linalg.norm(trail[:, 0] - trail[:, 1], axis=1)
    assert gap.min() > 0.5 - 0.01


@pytest.mark.parametrize("speed", [2.0, 3.0])
def test_a_runner_covers_ground_at_its_speed(speed):
    crowd = Crowd([SimHuman("r", (1.0, 5.0), ((19.0, 5.0),), speed)], ROOM, seed=0)
    trail = _run(crowd, 15.0)[:, 0]
    x = trail[:, 0]
    start, end = np.argmax(x > 4.0), np.argmax(x > 15.0)
    assert 0.9 * speed <= 11.0 / ((end - start) * DT) <= 1.1 * speed
    assert np.abs(trail[start:end, 1] - 5.0).max() < 0.2  # straight, down the open room
    assert crowd.at_goal[0]


def test_a_pair_walks_side_by_side_along_the_leaders_route():
    # Round a block and back: the companion keeps its own pace out of it (0.9) and takes the leader's (1.3).
    block = ((8.0, 3.0), (12.0, 7.0))
    crowd = Crowd([SimHuman("a", (1.0, 2.0), ((19.0, 8.0), (1.0, 8.0)), 1.3),
                   SimHuman("b", (1.0, 1.3), (), 0.9, companion="a")], ROOM, [block], seed=2)
    trail = _run(crowd, 40.0)
    offset = trail[:, 1] - trail[:, 0]
    apart = np.linalg.norm(offset, axis=1)
    walking = slice(round(2.0 / DT), round(30.0 / DT))
    assert apart.min() > 0.5 - 0.01  # never overlapping
    assert np.mean((apart[walking] > 0.6) & (apart[walking] < 0.8)) > 0.9
    # Beside, not behind: the offset is across the leader's direction of travel.
    heading = np.diff(trail[:, 0], axis=0)
    heading /= np.maximum(np.linalg.norm(heading, axis=1), 1e-9)[:, None]
    along = np.abs(np.einsum("tk,tk->t", offset[1:], heading))[walking]
    assert np.mean(along < 0.3) > 0.9
    assert crowd.at_goal.all() and np.linalg.norm(trail[-1, 1] - (1.0, 8.0)) < 1.0
    assert _box_gap(trail.reshape(-1, 2), *block).min() >= 0.25 - 1e-9


def test_a_pair_goes_through_a_doorway_one_behind_the_other():
    crowd = Crowd([SimHuman("a", (1.0, 5.0), ((11.0, 5.0),), 1.2), SimHuman("b", (1.0, 4.3), (), companion="a")],
                  DOOR_ROOM, DOOR_WALL, seed=0)
    trail = _run(crowd, 20.0)
    assert crowd.at_goal.all() and np.linalg.norm(trail[-1, 1] - trail[-1, 0]) < 1.0  # side by side again
    for wall in DOOR_WALL:
        assert _box_gap(trail, *wall).min() >= 0.25 - 1e-9
    in_door = np.abs(trail[:, 0, 0] - 6.0) < 0.1
    offset = (trail[:, 1] - trail[:, 0])[in_door]
    assert np.all(offset[:, 0] < -0.3)  # while the leader is in the doorway, the companion is behind...
    assert np.linalg.norm(trail[:, 1] - trail[:, 0], axis=1).max() < 1.6  # ...close behind


# With the push-away of drones on the floor switched off, only the contact constraint keeps people out.
CONTACT_ONLY = SocialForceParams(parked_strength_mps2=0.0)
FOOTPRINT_M = 0.25 + SocialForceParams().robot_radius_m


@pytest.mark.parametrize("params", [SocialForceParams(), CONTACT_ONLY], ids=["default", "contact-only"])
def test_a_route_across_a_pad_goes_round_the_drone_on_it(params):
    for seed in range(3):
        crowd = Crowd([SimHuman("a", (1.0, 5.0), ((11.0, 5.0),), 1.2)], DOOR_ROOM, seed=seed, params=params)
        trail = _run(crowd, 15.0, np.array([[6.0, 5.0, 0.0]]))[:, 0]
        assert np.linalg.norm(trail - (6.0, 5.0), axis=1).min() >= FOOTPRINT_M - 1e-9
        assert crowd.at_goal[0]


@pytest.mark.parametrize("params", [SocialForceParams(), CONTACT_ONLY], ids=["default", "contact-only"])
def test_nobody_steps_onto_a_parked_drone_even_with_the_pad_as_their_goal(params):
    # Three people head for the pad from three sides: they stop beside the drone, never on it.
    pad = np.array([6.0, 5.0])
    starts = [pad + 4.0 * np.array([np.cos(a), np.sin(a)]) for a in (0.3, 2.4, 4.4)]
    crowd = Crowd([SimHuman(f"h{k}", tuple(s), (tuple(pad),), 1.3) for k, s in enumerate(starts)],
                  DOOR_ROOM, seed=4, params=params)
    trail = _run(crowd, 20.0, np.array([[*pad, 0.05]]))
    assert np.linalg.norm(trail - pad, axis=2).min() >= FOOTPRINT_M - 1e-9
    assert crowd.at_goal.all() and np.linalg.norm(trail[-1] - pad, axis=1).max() < 1.5


def test_people_keep_well_clear_of_a_hovering_drone_in_their_way():
    closest = []
    for seed in range(3):
        crowd = Crowd([SimHuman("a", (1.0, 5.0), ((11.0, 5.0),), 1.2)], ((0.0, 0.0), (12.0, 10.0)), seed=seed)
        trail = _run(crowd, 15.0, np.array([[6.0, 5.0, 1.2]]))[:, 0]
        closest.append(np.linalg.norm(trail - (6.0, 5.0), axis=1).min())
        assert crowd.at_goal[0]
    # A person would come within 0.45 m (bodies touching); people give a drone about a metre more.
    assert min(closest) > 1.1


@pytest.mark.parametrize("seed", [0, 1])
def test_people_standing_by_a_drone_that_hovers_near_their_spot_settle_instead_of_circling(seed):
    # Four people (one pair) stand at a door; then a drone comes to hover 0.8 m from it, swaying as
    # an escaping robot does. Pushed off their spots, they pushed back for ever and, with each
    # other's pushes, circled at 0.3-0.7 m/s (a corridor scene: for a minute, so the predictor saw
    # walkers and the robot could only escape). They now stand where they were pushed.
    goal = (10.0, 5.0)
    people = [SimHuman("a", (6.0, 5.0), (goal,), 1.2), SimHuman("b", (5.0, 4.0), (goal,), 1.2),
              SimHuman("c", (5.0, 6.0), (goal,), 1.2), SimHuman("d", (4.0, 5.0), (goal,), 1.2, 0.25, "stop", (), "c")]
    crowd = Crowd(people, ((0.0, 0.0), (12.0, 10.0)), seed=seed)
    speeds, closest = [], np.inf
    for k in range(round(60.0 / DT)):
        t = k * DT
        drone = (10.7, 4.6 + 0.15 * np.sin(0.5 * t), 1.0) if t > 12.0 else (11.5, 9.5, 0.0)
        crowd.step(DT, np.array([drone]))
        if t > 50.0:
            closest = min(closest, np.linalg.norm(crowd.positions - drone[:2], axis=1).min())
            speeds.append(np.linalg.norm(crowd.velocities, axis=1))
    assert crowd.at_goal.all()
    assert np.mean(speeds, axis=0).max() < 0.15, np.mean(speeds, axis=0)
    assert closest > 1.0  # at the berth people give a drone


@pytest.mark.parametrize("seed", [0, 1])
def test_two_people_each_way_cross_a_wall_through_a_1m_doorway(seed):
    humans = [SimHuman("l1", (1.0, 2.0), ((11.0, 8.0),), 1.2), SimHuman("l2", (1.5, 8.0), ((11.0, 3.0),), 1.0),
              SimHuman("r1", (11.0, 2.0), ((1.0, 8.0),), 1.3), SimHuman("r2", (10.5, 7.0), ((1.0, 3.0),), 1.1)]
    crowd = Crowd(humans, DOOR_ROOM, DOOR_WALL, seed=seed)
    trail = _run(crowd, 60.0)
    assert crowd.at_goal.all(), f"stuck: {np.array(crowd.ids)[~crowd.at_goal]}"
    for wall in DOOR_WALL:
        assert _box_gap(trail, *wall).min() >= 0.25 - 1e-9
    crossed = np.argmax(trail[:, :, 0] > 6.0, axis=0)
    assert np.all(np.abs(trail[crossed[:2], [0, 1], 1] - 5.0) < 0.5)  # through the doorway, not round it


@pytest.mark.parametrize("seed", [0, 1])
def test_counterflows_through_a_doorway_do_not_jam(seed):
    # Four each way through the 1 m doorway. Pure social forces jam here (measured: 6 of 8 through
    # in 120 s, every seed, with yield_s = 0); someone giving way gets all through in about 30 s.
    humans = [SimHuman(f"l{k}", (1.0 + k % 2, 1.5 + 2 * k), ((11.0, 1.5 + 2 * k),), 1.1 + 0.05 * k) for k in range(4)]
    humans += [SimHuman(f"r{k}", (11.0 - k % 2, 2.5 + 2 * k), ((1.0, 2.5 + 2 * k),), 1.2 + 0.05 * k) for k in range(4)]
    crowd = Crowd(humans, DOOR_ROOM, DOOR_WALL, seed=seed)
    trail = _run(crowd, 60.0)
    assert crowd.at_goal.all(), f"jammed: {np.array(crowd.ids)[~crowd.at_goal]}"
    for wall in DOOR_WALL:
        assert _box_gap(trail, *wall).min() >= 0.25 - 1e-9


def test_people_keep_off_a_corner_they_walk_round():
    # The shortest path grazes the block's corner at (8, 6); people swing wide of it.
    block = ((6.0, 0.0), (8.0, 6.0))
    crowd = Crowd([SimHuman("a", (3.0, 2.0), ((13.0, 2.0),), 1.2)], ((0.0, 0.0), (16.0, 10.0)), [block], seed=0)
    trail = _run(crowd, 25.0)[:, 0]
    assert crowd.at_goal[0]
    # Body to block (measured ~0.54 m); an exact shortest path with the predictor's margin keeps 0.15 m.
    assert _box_gap(trail, *block).min() - 0.25 > 0.4


def test_the_fleet_file_s_waits_runners_and_pairs_reach_the_crowd():
    fleet = parse_fleet("""
name = "crowd"
[arena]
min = [0.0, 0.0, 0.0]
max = [20.0, 10.0, 3.0]
[[robots]]
id = "cf1"
priority = 0
uri = "udp://127.0.0.1:19999"
start = [15.0, 1.0, 0.0]
goal = [15.0, 2.0, 0.0]
[[humans]]
id = "a"
start = [1.0, 5.0]
goals = [[10.0, 5.0], [18.0, 5.0]]
wait_s = [3.0, 0.0]
after_last_goal = "loop"
[[humans]]
id = "b"
start = [1.0, 4.3]
goals = [[1.0, 1.0]]
companion = "a"
[[humans]]
id = "r"
start = [1.0, 8.0]
goals = [[19.0, 8.0]]
speed_mps = 3.0
""")
    crowd = Crowd.from_fleet(fleet)
    assert list(crowd.follows) == [False, True, False]
    np.testing.assert_allclose(crowd.speed, [1.2, 1.2, 3.0])
    while not crowd.waiting[0] and crowd.time < 15.0:
        crowd.step(DT)
    assert crowd.waiting[1] and np.linalg.norm(crowd.positions[0] - (10.0, 5.0)) < 0.3  # the pair stands...
    _run(crowd, 2.8)
    assert crowd.waiting.sum() == 2 and np.linalg.norm(crowd.positions[1] - crowd.positions[0]) < 1.0  # together
    _run(crowd, 0.4)
    assert not crowd.waiting.any()  # ...for its 3 s
    assert crowd.at_goal[2]  # the runner: 18 m in well under 10 s


def test_people_given_one_start_stand_side_by_side_from_the_first_step():
    # Five come in by the same door next to the wall: apart at once, and no shove faster than a walk.
    crowd = Crowd([SimHuman(f"h{k}", (0.5, 5.0), ((11.0, 5.0),), 1.2) for k in range(5)], DOOR_ROOM, seed=0)
    p = crowd.positions
    gaps = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(5)
    assert gaps.min() >= 0.5 - 1e-6 and np.all(p[:, 0] >= 0.25 - 1e-9)
    for _ in range(50):
        crowd.step(DT)
        assert np.linalg.norm(crowd.velocities, axis=1).max() <= SocialForceParams().max_speed_factor * 1.2 + 1e-9


def test_companions_must_be_in_the_crowd_and_not_a_loop():
    with pytest.raises(ValueError):
        Crowd([SimHuman("a", (1.0, 1.0), ((2.0, 2.0),), companion="z")], ((0.0, 0.0), (5.0, 5.0)))
    with pytest.raises(ValueError):
        Crowd([SimHuman("a", (1.0, 1.0), (), companion="b"), SimHuman("b", (1.5, 1.0), (), companion="a")],
              ((0.0, 0.0), (5.0, 5.0)))
    with pytest.raises(ValueError):
        Crowd([SimHuman("a", (1.0, 1.0), ((2.0, 2.0),), wait_s=(1.0, 2.0))], ((0.0, 0.0), (5.0, 5.0)))


def test_same_seed_same_crowd_with_every_behaviour():
    def run(seed):
        crowd = Crowd([SimHuman("a", (1.0, 2.0), ((11.0, 8.0), (1.0, 2.0)), after_last_goal="loop", wait_s=(1.0, 2.0)),
                       SimHuman("b", (1.0, 1.3), (), companion="a"),
                       SimHuman("r", (11.0, 2.0), ((1.0, 8.0),), 2.5)], DOOR_ROOM, DOOR_WALL, seed=seed)
        _run(crowd, 20.0, np.array([[3.0, 5.0, 0.0], [9.0, 5.0, 1.0]]))
        return crowd.positions

    assert np.array_equal(run(7), run(7))
    assert not np.array_equal(run(7), run(8))


@pytest.mark.process
def test_the_crowd_does_not_import_the_predictor():
    code = ("import sys, scaffold_agents.sim.humans, scaffold_agents.sim.navfield; "
            "print(sorted(m for m in sys.modules if m.startswith('scaffold_agents.human_pred')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_the_crowd_bench_measures_a_step():
    from argparse import Namespace

    from scaffold_agents.sim.crowd_bench import run
    from tests.fleets import ROOT

    result = run(Namespace(fleet=str(ROOT / "deploy" / "paper.toml"), humans="4,12", steps=20, repeats=1, seed=0))
    assert [row["humans"] for row in result["crowds"]] == [4, 12]
    assert all(row["step_us"] > 0 and row["build_ms"] >= 0 for row in result["crowds"])


# A corridor 1.6 m wide and 4 m long, x in [6, 10], y in [4.2, 5.8], between two rooms.
CORRIDOR_ROOM = ((0.0, 0.0), (16.0, 10.0))
CORRIDOR = [((6.0, 0.0), (10.0, 4.2)), ((6.0, 5.8), (10.0, 10.0))]


def test_passages_are_the_doorways_and_corridors_and_nothing_in_an_open_room():
    from scaffold_agents.sim.navfield import boxes_array, room_grid
    from scaffold_agents.sim.passages import Passages

    def passages(arena, boxes):
        grid = room_grid(np.array(arena[0]), np.array(arena[1]), boxes_array(boxes), 0.25)
        return Passages(grid.clearance, grid.origin, grid.h, 2.4, 0.4)

    corridor = passages(CORRIDOR_ROOM, CORRIDOR)
    assert corridor.count == 1
    inside = np.column_stack([np.linspace(6.1, 9.9, 20), np.full(20, 5.0)])
    assert (corridor.label_at(inside) == 1).all()
    rooms = np.array([[3.0, 5.0], [13.0, 5.0], [0.3, 0.3], [15.7, 9.7], [3.0, 0.2]])
    assert (corridor.label_at(rooms) == 0).all()
    assert (corridor.near_label_at(np.array([[5.7, 5.0], [10.3, 5.0]])) == 1).all()  # at the mouths
    assert (corridor.near_label_at(np.array([[5.3, 5.0]])) == 0).all()
    door = passages(DOOR_ROOM, DOOR_WALL)
    assert door.count == 1 and door.label_at(np.array([[6.0, 5.0]]))[0] == 1
    assert door.label_at(np.array([[5.0, 5.0], [7.0, 5.0]])).tolist() == [0, 0]
    assert passages(ROOM, []).count == 0


def _through_the_corridor(drone, seconds: float, **params):
    """A person walking west to east through the corridor, a drone (x, y, z) or none."""
    crowd = Crowd([SimHuman("a", (2.0, 5.0), ((14.0, 5.0),), 1.3)], CORRIDOR_ROOM, CORRIDOR, seed=4,
                  params=SocialForceParams(**params))
    robots = None if drone is None else np.array([drone], dtype=float)
    return _run(crowd, seconds, robots)[:, 0], crowd


def test_a_person_waits_aside_before_a_corridor_a_drone_flies_in_then_walks_through_once_it_is_out():
    drone = (8.0, 5.0, 1.0)
    trail, crowd = _through_the_corridor(drone, 15.0)
    assert trail[:, 0].max() < 6.0 - 0.25  # never entered
    waited = trail[-1]
    # Before the mouth and beside it: out of the strip the corridor (y 4.2-5.8) sweeps, so the drone
    # can come out (in front of it, 0.9 m off their way, they stood in its path out).
    assert 6.0 - 2.6 < waited[0] and abs(waited[1] - 5.0) > 0.8 + 0.7
    assert np.linalg.norm(np.diff(trail[-100:], axis=0), axis=1).max() / DT < 0.1  # standing
    for _ in range(round(12.0 / DT)):  # the drone has left the corridor (landed far away in the east room)
        crowd.step(DT, np.array([[15.0, 9.0, 0.0]]))
    assert crowd.at_goal[0] and np.linalg.norm(crowd.positions[0] - (14.0, 5.0)) < 0.35
    # Without a drone (or with one on the floor of the other room) nobody waits.
    alone, _ = _through_the_corridor(None, 12.0)
    assert alone[-1, 0] > 13.0


def test_a_person_waits_beside_a_doorway_a_drone_hovers_in_not_in_front_of_it():
    # The wall at x 5.9-6.1 has a door at y 4.5-5.5; the person walks from the west room to the east one.
    crowd = Crowd([SimHuman("a", (2.0, 5.2), ((10.0, 5.0),), 1.3)], DOOR_ROOM, DOOR_WALL, seed=4)
    trail = _run(crowd, 12.0, np.array([[6.0, 5.0, 1.0]]))[:, 0]
    assert trail[:, 0].max() < 5.9 and crowd.passage_wait[0]
    waited = trail[-1]
    assert 6.0 - 2.6 < waited[0] and (waited[1] < 4.5 - 0.7 or waited[1] > 5.5 + 0.7)
    assert crowd.passages.beside_mouth(np.array([[4.0, 5.2], [4.0, 2.0]]), np.array([1, 1]), 0.9).tolist() == [
        [4.0, 5.5 + 0.9], [4.0, 2.0]]  # to the nearer side of the band; out of it already: unchanged


def test_a_person_waits_at_most_their_patience_and_one_already_inside_walks_on():
    crowd = Crowd([SimHuman("a", (2.0, 5.0), ((14.0, 5.0),), 1.3)], CORRIDOR_ROOM, CORRIDOR, seed=4,
                  params=SocialForceParams(passage_patience_s=6.0))
    waiting, xs = [], []
    for _ in range(round(25.0 / DT)):
        crowd.step(DT, np.array([[8.0, 5.0, 1.0]]))
        waiting.append(bool(crowd.passage_wait[0]))
        xs.append(crowd.positions[0, 0])
    assert 6.0 - DT <= sum(waiting) * DT <= 6.0 + 2 * DT  # once, for the patience, then no more
    assert max(xs) > 6.2  # then walked in (the drone must get out of the way)
    # Someone already in the corridor when the drone comes into it is not sent back.
    crowd = Crowd([SimHuman("b", (6.5, 5.0), ((14.0, 5.0),), 1.3)], CORRIDOR_ROOM, CORRIDOR, seed=4)
    trail = _run(crowd, 10.0, np.array([[9.8, 5.0, 1.0]]))[:, 0]
    assert (trail[:, 0] >= 6.4).all() and not crowd.passage_wait[0]


def test_nobody_settles_for_good_in_a_corridors_mouth_queueing_for_a_taken_door():
    # "a" stands for good at a door 0.9 m past the corridor's east end; "b" and "c" come through behind.
    door = (10.9, 5.0)
    crowd = Crowd([SimHuman("a", (9.5, 5.0), (door,), 1.2), SimHuman("b", (2.0, 5.0), (door,), 1.2),
                   SimHuman("c", (1.0, 5.0), (door,), 1.2)], CORRIDOR_ROOM, CORRIDOR, seed=2)
    _run(crowd, 30.0)
    assert crowd.at_goal.all()
    passages = crowd.passages
    for p in crowd.positions[1:]:
        assert passages.near_label_at(p[None])[0] == 0 and passages.label_at(p[None])[0] == 0
        assert p[0] > 10.0 and np.hypot(p[0] - 10.0, p[1] - 5.0) > 1.0  # out in the room, not in the mouth
