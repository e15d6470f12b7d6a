"""The collision, separation and TEB definitions of docs/metrics.md, on hand-made arrays."""

from types import SimpleNamespace

import numpy as np

from scaffold_agents.record import metrics as m


def test_episodes_count_runs_not_samples():
    flags = np.array([0, 1, 1, 1, 0, 0, 1, 0, 1, 1], dtype=bool)
    assert m.episodes(flags) == 3
    assert m.episodes(np.ones(5, bool)) == 1 and m.episodes(np.zeros(5, bool)) == 0
    assert m.episodes(np.zeros((0, 2), bool)).tolist() == [0, 0]
    t = np.arange(10) * 0.1
    assert m.episode_spans(t, flags) == [(0.1, 0.30000000000000004), (0.6000000000000001, 0.6000000000000001),
                                         (0.8, 0.9)]
    assert m.onsets(flags[:, None]) == [(1, 0), (6, 0), (8, 0)]


def test_robot_robot_contact_is_centre_distance_below_sum_of_radii():
    gap = np.array([0.5, 0.26, 0.24, 0.1, 0.24, 0.3, 0.2, 0.5])  # centre distances over time
    pos = np.zeros((gap.size, 2, 3))
    pos[:, 1, 0] = gap
    radii = np.array([0.1, 0.15])  # contact below 0.25
    result = m.robot_robot(pos, radii)
    assert result["contacts"] == 2  # [0.24, 0.1, 0.24] and [0.2]
    assert result["pairs"] == {(0, 1): 2}
    assert result["min_distance_m"] == 0.1 and np.isclose(result["min_clearance_m"], -0.15)
    assert np.allclose(result["series"], gap)
    exactly = np.zeros((1, 2, 3))
    exactly[0, 1, 2] = 0.25  # touching is not a contact
    assert m.robot_robot(exactly, radii)["contacts"] == 0


def test_robot_robot_ignores_missing_samples_and_counts_pairs():
    pos = np.zeros((3, 3, 3))
    pos[:, 1, 0] = 5.0
    pos[:, 2, 0] = 5.1  # robots 1 and 2 touch throughout
    pos[1, 2] = np.nan  # robot 2 missing from one sample: the episode is split
    result = m.robot_robot(pos, np.full(3, 0.1))
    assert result["pairs"] == {(1, 2): 2} and result["contacts"] == 2
    assert np.isclose(result["min_distance_m"], 0.1)


def test_robot_human_uses_horizontal_distance_below_human_height():
    robot = np.array([[[0.0, 0.0, 1.0]], [[0.0, 0.0, 2.5]], [[0.3, 0.0, 1.9]], [[0.3, 0.0, 1.9]]])
    human = np.zeros((4, 1, 3))
    result = m.robot_human(robot, np.array([0.1]), human, np.array([0.25]), human_height_m=2.0)
    # sample 0: directly above a human's head height? no: 1.0 m is inside the column -> contact;
    # sample 1: above the column -> no contact; samples 2-3: 0.3 < 0.35 at 1.9 m -> one more episode.
    assert result["contacts"] == 2
    assert np.isclose(result["min_distance_m"], 0.0)
    assert np.isnan(result["series"][1])  # above the humans: not a separation that matters


def test_point_box_distance_and_static_contact():
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([1.0, 1.0, 1.0])
    points = np.array([[0.5, 0.5, 0.5], [1.5, 0.5, 0.5], [2.0, 2.0, 0.5], [1.05, 1.05, 1.05]])
    assert np.allclose(m.point_box_distance(points, lo, hi), [0.0, 0.5, np.sqrt(2), np.sqrt(3 * 0.05**2)])
    xs = np.array([1.5, 1.09, 1.2, 1.05, 1.05, 1.5])
    pos = np.zeros((xs.size, 1, 3))
    pos[:, 0] = np.column_stack([xs, np.full(xs.size, 0.5), np.full(xs.size, 0.5)])
    result = m.robot_static(pos, np.array([0.1]), [(lo, hi)])
    assert result["contacts"] == 2 and result["pairs"] == {(0, 0): 2}
    assert np.isclose(result["min_clearance_m"], -0.05)
    # A corner: the sphere reaches the box diagonally only if the corner distance is below the radius.
    corner = np.array([[[1.06, 1.06, 0.5]], [[1.08, 1.08, 0.5]]])
    assert m.robot_static(corner, np.array([0.1]), [(lo, hi)])["contacts"] == 1


def test_plan_in_force_and_interpolation():
    made = np.array([10.0, 11.0, 12.0])
    assert m.plan_in_force_index(made, np.array([9.9, 10.0, 10.5, 11.0, 13.0])).tolist() == [-1, 0, 0, 1, 2]
    times = np.array([10.0, 12.0])
    positions = np.array([[0.0, 0.0, 1.0], [2.0, 0.0, 1.0]])
    ref = m.interpolate_path(times, positions, np.array([9.0, 11.0, 15.0]))
    assert np.isnan(ref[0]).all() and np.allclose(ref[1], [1.0, 0.0, 1.0]) and np.allclose(ref[2], [2.0, 0.0, 1.0])


def _plan(made_at, offset=0.0, teb=(0.2, 0.2, 0.1), state="nominal"):
    times = np.array([0.0, 100.0])
    positions = np.array([[0.0, offset, 1.0], [100.0, offset, 1.0]])
    return SimpleNamespace(made_at=made_at, times=times, positions=positions, teb=np.array(teb), state=state)


def test_teb_violations_against_the_plan_in_force_while_airborne():
    t = np.arange(0.0, 20.0, 0.1)
    truth = np.column_stack([t, np.zeros_like(t), np.ones_like(t)])
    truth[t >= 10.0, 1] = 1.0  # from t = 10 the robot flies 1 m to the side ...
    plans = [_plan(0.0), _plan(10.0, offset=1.0)]  # ... because its plan made at t = 10 says so
    airborne = np.ones(t.size, bool)
    assert m.teb_check(t, truth, airborne, plans)["violations"] == 0
    # Without the replan, the same truth is one long violation.
    assert m.teb_check(t, truth, airborne, plans[:1])["violations"] == 1
    # Two excursions of 0.3 m in z (TEB 0.1): two episodes, spans reported.
    bent = truth.copy()
    bent[(t > 3) & (t < 4), 2] += 0.3
    bent[(t > 6) & (t < 6.35), 2] -= 0.3
    result = m.teb_check(t, bent, airborne, plans)
    assert result["violations"] == 2 and np.isclose(result["max_excess_m"], 0.2)
    assert [round(a, 1) for a, _ in result["spans"]] == [3.1, 6.1]
    # Not airborne during the first excursion: it does not count.
    grounded = airborne & ~((t > 2.5) & (t < 4.5))
    assert m.teb_check(t, bent, grounded, plans)["violations"] == 1
    # A grounded plan in force is not a flight reference.
    assert m.teb_check(t, bent, airborne, [_plan(0.0, state="grounded")])["violations"] == 0
    # Exactly on the boundary is inside.
    edge = truth.copy()
    edge[:, 1] += 0.2
    assert m.teb_check(t[t < 9], edge[t < 9], airborne[t < 9], plans)["violations"] == 0


def test_percentile_skips_non_finite():
    assert m.percentile([1.0, np.nan, 3.0, np.inf], 50) == 2.0
    assert m.percentile([], 99) is None
