"""A stop signal to a flying robot: it lands where it is first, then exits (robot/runner.land_on_signal)."""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest

from tests.fleets import shortened_pair

pytestmark = pytest.mark.process  # starts OS processes or zenoh sessions


def test_sigterm_in_flight_lands_where_the_drone_is_then_exits_0(lab_factory, tmp_path):
    lab = lab_factory(shortened_pair(tmp_path))
    child = lab.start_robot("cf1")

    def cruising():
        position = lab.watch.truth_position("cf1")
        return lab.watch.mode("cf1") == "flying" and position is not None and position[2] > 0.6

    lab.watch.wait(cruising, 60, "cf1 cruising")
    at_signal = lab.watch.truth_position("cf1").copy()
    child.proc.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + 30
    while child.returncode() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    assert child.returncode() == 0, f"exit {child.returncode()}\n{lab.logs()}"
    assert "signal received in flight: landing before exit" in child.log_path.read_text()
    child.expected_exit = True
    time.sleep(0.5)
    final = lab.watch.truth_position("cf1")
    goal = np.array(lab.fleet.robot("cf1").goal)
    assert final[2] < 0.1, f"not on the floor: {final}"
    # Where it was when told to stop (it flies on for a braking distance), not at its goal.
    assert np.linalg.norm(final[:2] - at_signal[:2]) < 1.0
    assert np.linalg.norm(final[:2] - goal[:2]) > 1.0
