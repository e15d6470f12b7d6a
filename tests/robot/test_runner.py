"""The loop schedule both runners share (scaffold robot's threads, the harness's event loop)."""

from __future__ import annotations

import pytest

from scaffold_agents.robot.runner import Schedule


def test_ticks_on_time_stay_on_the_absolute_schedule():
    schedule = Schedule(0.1, 10.0)
    assert not schedule.due(9.99) and schedule.due(10.0)
    for k in range(1, 6):
        schedule.ticked(10.0 + (k - 1) * 0.1 + 0.03)  # each tick takes 30 ms of its 100
        assert schedule.next_s == pytest.approx(10.0 + k * 0.1)


def test_a_tick_that_overruns_is_not_made_up():
    schedule = Schedule(0.1, 10.0)
    schedule.ticked(10.35)  # the tick due at 10.0 took 350 ms
    assert schedule.next_s == 10.35  # the next one at once, not four to catch up
    schedule.ticked(10.36)
    assert schedule.next_s == pytest.approx(10.45)  # and on a period from there
