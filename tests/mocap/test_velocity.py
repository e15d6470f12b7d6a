"""The least-squares velocity: exact on lines, robust to dropped frames, jitter, gaps and jumps."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from scaffold_agents.mocap.velocity import VelocityEstimator


def feed(estimator, times, positions):
    out = None
    for t, p in zip(times, positions):
        out = estimator.update(float(t), tuple(float(c) for c in p))
    return np.array(out)


def test_first_sample_has_no_velocity():
    assert VelocityEstimator().update(100.0, (1.0, 2.0, 3.0)) == (0.0, 0.0, 0.0)


@given(
    v=st.tuples(*[st.floats(-3, 3)] * 3),
    p0=st.tuples(*[st.floats(-10, 10)] * 3),
    t0=st.floats(0, 2e9),
    keep=st.lists(st.booleans(), min_size=30, max_size=30),
)
@settings(max_examples=60, deadline=None)
def test_constant_velocity_is_exact_with_dropped_frames_at_any_epoch(v, p0, t0, keep):
    # Uneven spacing (dropped frames) and a Unix-sized epoch must not bias a line's slope.
    assume(any(keep[1:]))
    times = t0 + 0.01 * np.flatnonzero([True, *keep[1:]])
    positions = np.array(p0) + np.outer(times - t0, v)
    est = feed(VelocityEstimator(reset_gap_s=1.0), times, positions)
    assert np.allclose(est, v, atol=1e-4 * max(1.0, abs(t0) * 1e-9) + 1e-6)


def test_noise_and_jitter_average_out_better_than_two_point_differences():
    rng = np.random.default_rng(0)
    v = np.array([0.5, -0.2, 0.1])
    n = 2000
    nominal = np.arange(n) * 0.01
    stamps = nominal + rng.normal(0, 0.0005, n)  # arrival jitter 0.5 ms
    positions = np.outer(nominal, v) + rng.normal(0, 0.001, (n, 3))  # 1 mm noise
    estimator = VelocityEstimator(window_s=0.05)
    ls = np.array([estimator.update(float(t), tuple(p)) for t, p in zip(stamps, positions)])[10:]
    two_point = (np.diff(positions, axis=0) / np.diff(stamps)[:, None])[10:]
    ls_err = np.sqrt(np.mean((ls - v) ** 2))
    tp_err = np.sqrt(np.mean((two_point - v) ** 2))
    assert ls_err < 0.06  # theory for N = 6, 1 mm, 100 Hz: ~0.024 m/s, plus the jitter's share
    assert ls_err < tp_err / 3


def test_gap_resets_and_the_next_sample_restarts():
    e = VelocityEstimator(reset_gap_s=0.2)
    feed(e, [0.0, 0.01, 0.02], [(0, 0, 0), (0.01, 0, 0), (0.02, 0, 0)])
    # 0.5 s later the body reappears elsewhere: no velocity across the gap.
    assert e.update(0.52, (3.0, 0.0, 0.0)) == (0.0, 0.0, 0.0)
    assert e.resets == 1
    vx = e.update(0.53, (3.01, 0.0, 0.0))[0]
    assert vx == pytest.approx(1.0)


def test_jump_resets():
    e = VelocityEstimator(max_speed_mps=10.0)
    feed(e, [0.0, 0.01], [(0, 0, 0), (0.001, 0, 0)])
    assert e.update(0.02, (0.5, 0.0, 0.0)) == (0.0, 0.0, 0.0)  # 0.5 m in 10 ms = 50 m/s: a flip
    assert e.resets == 1


def test_time_going_backwards_resets():
    e = VelocityEstimator()
    feed(e, [1.0, 1.01], [(0, 0, 0), (0.01, 0, 0)])
    assert e.update(1.005, (0.01, 0.0, 0.0)) == (0.0, 0.0, 0.0)
    assert e.resets == 1


def test_window_keeps_two_samples_across_a_dropped_frame():
    e = VelocityEstimator(window_s=0.015)
    feed(e, [0.0, 0.01], [(0, 0, 0), (0.01, 0, 0)])
    vx = e.update(0.04, (0.04, 0.0, 0.0))[0]  # two frames lost: older than the window, still used
    assert math.isclose(vx, 1.0, rel_tol=1e-9)


def test_window_forgets_old_motion():
    e = VelocityEstimator(window_s=0.05)
    t = np.arange(0, 1, 0.01)
    x = np.where(t < 0.5, t, 0.5)  # moves at 1 m/s, then stops
    v = feed(e, t, np.column_stack([x, 0 * t, 0 * t]))
    assert abs(v[0]) < 1e-9
