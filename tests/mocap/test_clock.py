"""The arrival-rhythm clock: live frames pass, frames around gaps and bursts are held."""

import numpy as np
import pytest

from scaffold_agents.mocap.clock import FrameClock, Verdict


def run(clock, arrivals):
    return [clock.on_frame(float(t)) for t in arrivals]


def steady(start, n, period=0.01, jitter=0.0, seed=0):
    rng = np.random.default_rng(seed)
    return start + np.arange(n) * period + rng.uniform(-jitter, jitter, n)


def test_learns_then_publishes_steady_jittery_frames():
    clock = FrameClock()
    verdicts = run(clock, steady(100.0, 200, jitter=0.002))
    first = verdicts.index(Verdict.PUBLISH)
    # Held: the first frame and 8 learning intervals; 2 warm-up frames; the third live interval publishes.
    assert verdicts[:9] == [Verdict.HOLD] * 9 and verdicts[9:11] == [Verdict.WARMUP] * 2
    assert first == 11
    assert set(verdicts[first:]) == {Verdict.PUBLISH}
    assert clock.period_s == pytest.approx(0.01, rel=0.1)
    assert clock.dropped == 0 and clock.state == "live"


def test_a_gap_holds_frames_until_the_rhythm_is_back():
    clock = FrameClock()
    run(clock, steady(0.0, 50))
    verdicts = run(clock, steady(0.49 + 0.05, 10))  # 50 ms of silence, then live again
    assert verdicts[0] is Verdict.HOLD
    assert verdicts[1:3] == [Verdict.WARMUP, Verdict.WARMUP]
    assert verdicts[3:] == [Verdict.PUBLISH] * 7
    assert clock.gaps == 1
    assert clock.dropped == 4  # 0.49 -> 0.54: the frames due at .50 .51 .52 .53 never came


def test_a_backlog_burst_after_a_stall_is_never_published():
    clock = FrameClock()
    run(clock, steady(0.0, 50))
    # The library delivers 20 buffered frames at once after a 200 ms stall.
    burst = 0.69 + np.arange(20) * 1e-5
    verdicts = run(clock, burst)
    assert Verdict.PUBLISH not in verdicts
    assert Verdict.WARMUP not in verdicts
    after = run(clock, burst[-1] + 0.01 * np.arange(1, 10))
    assert after[:2] == [Verdict.WARMUP, Verdict.WARMUP] and after[2:] == [Verdict.PUBLISH] * 7


def test_single_dropped_frame_is_not_a_gap():
    clock = FrameClock()
    run(clock, steady(0.0, 50))
    assert clock.on_frame(0.49 + 0.02) is Verdict.PUBLISH  # one frame missing
    assert clock.dropped == 1 and clock.gaps == 0


def test_rate_change_is_relearned():
    clock = FrameClock(relearn_after_s=0.5)
    run(clock, steady(0.0, 50))
    verdicts = run(clock, 0.49 + steady(0.0033, 600, period=0.0033))  # the operator went to 300 Hz
    assert verdicts[-1] is Verdict.PUBLISH
    assert clock.period_s == pytest.approx(0.0033, rel=0.05)


def test_restart_forgets_the_rhythm_not_the_counters():
    clock = FrameClock()
    run(clock, steady(0.0, 50))
    held = clock.held
    clock.restart()
    assert clock.state == "learning"
    assert clock.on_frame(10.0) is Verdict.HOLD
    assert clock.held == held + 1
