"""The exact continuous-time tests agree with dense sampling."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from scaffold_agents.robot.planner.geometry import segment_blocked, obstacle_step_bounds, segment_hits_static
from scaffold_agents.robot.planner.obstacle_map import pack_obstacles
from scaffold_agents.robot.planner.peer_model import MovingBox

coord = st.floats(-3, 3, allow_nan=False)


def sampled_overlap(p0, p1, t0, t1, box: MovingBox, n=4001):
    ts = np.linspace(t0, t1, n)
    p = p0 + (p1 - p0) * ((ts - t0) / max(t1 - t0, 1e-12))[:, None]
    lo, hi = box.at(ts)
    inside = np.all((p > lo - box.half_width) & (p < hi + box.half_width), axis=1)
    valid = (ts >= box.valid_from) & (ts <= box.valid_until)
    return (inside & valid).any(), ((np.minimum(p - lo + box.half_width, hi + box.half_width - p)).min(axis=1) * valid).max()


@settings(max_examples=300, deadline=None)
@given(st.lists(coord, min_size=6, max_size=6), st.lists(coord, min_size=12, max_size=12),
       st.floats(0.05, 1.0), st.floats(0.0, 0.6))
def test_moving_box_test_matches_dense_sampling(ends, corners, half, grow):
    p0, p1 = np.array(ends[:3]), np.array(ends[3:])
    c = np.array(corners).reshape(4, 3)
    times = np.array([0.2, 0.5, 0.9, 1.4])
    lo = c - grow * np.arange(4)[:, None]
    hi = c + grow * np.arange(4)[:, None]
    box = MovingBox(times, lo, hi, -np.inf, np.inf, np.full(3, half), "x", "commit")
    ob = pack_obstacles([box], 0.0)
    active = np.zeros(1, dtype=np.bool_)
    bb = np.zeros((1, 2, 3))
    scratch = np.zeros((4, 3))
    obstacle_step_bounds(0.0, 1.6, ob.kernel_args(), active, bb, scratch)
    exact = segment_blocked(0.0, 1.6, p0, p1, active, bb, ob.kernel_args(), scratch)
    sampled, depth = sampled_overlap(p0, p1, 0.0, 1.6, box)
    if sampled and depth > 1e-9:
        assert exact
    elif exact:
        # a true overlap missed between samples can only be a sliver
        assert depth > -0.01


@settings(max_examples=300, deadline=None)
@given(st.lists(coord, min_size=6, max_size=6), st.lists(st.floats(-2, 2), min_size=6, max_size=6), st.floats(0.0, 0.5))
def test_static_slab_test_matches_dense_sampling(ends, corners, half):
    p0, p1 = np.array(ends[:3]), np.array(ends[3:])
    a, b = np.array(corners[:3]), np.array(corners[3:])
    box = np.stack([np.minimum(a, b), np.maximum(a, b) + 0.01])[None]
    hw = np.full(3, half)
    exact = segment_hits_static(p0, p1, hw, np.full(3, -10.0), np.full(3, 10.0), box, False)
    s = np.linspace(0, 1, 4001)[:, None]
    p = p0 + (p1 - p0) * s
    depth = np.minimum(p - box[0, 0] + hw, box[0, 1] + hw - p).min(axis=1).max()
    if depth > 1e-9:  # clearly inside somewhere (float slivers at the boundary prove nothing)
        assert exact
    elif exact:
        assert depth > -0.01


def test_floor_is_only_exempt_when_asked():
    hw = np.full(3, 0.3)
    lo, hi = np.zeros(3), np.full(3, 3.0)
    none = np.zeros((0, 2, 3))
    p0, p1 = np.array([1.0, 1.0, 0.0]), np.array([1.0, 1.0, 0.5])
    assert segment_hits_static(p0, p1, hw, lo, hi, none, False)
    assert not segment_hits_static(p0, p1, hw, lo, hi, none, True)
    assert segment_hits_static(np.array([1.0, 1.0, 2.9]), np.array([1.0, 1.0, 2.9]), hw, lo, hi, none, True)  # ceiling
