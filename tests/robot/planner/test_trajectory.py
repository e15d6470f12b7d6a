import numpy as np
import pytest

from scaffold_agents.robot.planner.trajectory import Trajectory


def line() -> Trajectory:
    return Trajectory.from_waypoints(np.array([10.0, 12.0, 13.0]), np.array([[0, 0, 0], [1, 0, 0], [1, 1, 1.0]]))


def test_interpolates_and_holds_after_the_end():
    tr = line()
    assert np.allclose(tr.position_at(11.0), [0.5, 0, 0])
    assert np.allclose(tr.position_at(np.array([9.0, 12.5, 99.0])), [[0, 0, 0], [1, 0.5, 0.5], [1, 1, 1]])
    assert np.allclose(tr.velocity_at(np.array([11.0, 12.5, 20.0])), [[0.5, 0, 0], [0, 1, 1], [0, 0, 0]])
    assert np.allclose(tr.velocities[-1], 0)
    assert tr.max_axis_speed() == pytest.approx(1.0)


def test_between_then_and_simplified_keep_the_path():
    tr = line()
    piece = tr.between(11.0, 12.5)
    assert piece.start_time == 11.0 and piece.end_time == 12.5
    assert np.allclose(piece.position_at(np.linspace(11, 12.5, 7)), tr.position_at(np.linspace(11, 12.5, 7)))
    joined = tr.between(10.0, 12.0).then(tr.between(12.0, 13.0))
    ts = np.linspace(9, 14, 51)
    assert np.allclose(joined.position_at(ts), tr.position_at(ts))
    dense = Trajectory.from_waypoints(np.arange(5.0), np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [2, 0, 0], [2, 1, 0]], float))
    simple = dense.simplified()
    assert len(simple) == 4  # the run 0 -> 2 is one segment; the wait is kept
    assert np.allclose(simple.position_at(np.linspace(0, 4, 41)), dense.position_at(np.linspace(0, 4, 41)))


def test_rejects_bad_input():
    with pytest.raises(ValueError):
        Trajectory.from_waypoints(np.array([0.0, 0.0]), np.zeros((2, 3)))
    with pytest.raises(ValueError):
        Trajectory.from_waypoints(np.array([0.0, np.nan]), np.zeros((2, 3)))
    with pytest.raises(ValueError):
        line().then(Trajectory.hover(13.0, np.array([5.0, 5, 5])))
