"""The dense risk bound of a slice covers every instant of it, also for a predictor that dips at its steps."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from scaffold_agents.robot.planner.human_window import PROBE_INSET_S, query_risk
from tests.robot.planner import scenes as S

CFG = S.config((10.0, 10.0, 3.0), human_speed_mps=1.5)
HALF = S.TEB + S.RADIUS

walker = st.builds(
    S.Walker,
    st.tuples(st.floats(2, 8), st.floats(2, 8)),
    st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)),
    st.just(S.T0),
    sigma=st.floats(0.1, 0.5),
    weight=st.floats(0.3, 1.0),
)


# A slice: the walkers, the robot's centre and velocity, the slice's time offset and length.
SLICE = (
    st.lists(walker, min_size=1, max_size=3),
    st.tuples(st.floats(3, 7), st.floats(3, 7)),
    st.tuples(st.floats(-0.4, 0.4), st.floats(-0.4, 0.4)),
    st.floats(0.0, 2.0),
    st.sampled_from([0.05, 0.1]),
)


def robot_box(centre, velocity) -> tuple[np.ndarray, np.ndarray]:
    return np.array([[centre[0], centre[1], 1.0]]), np.array([[velocity[0], velocity[1], 0.0]])


@settings(max_examples=200, deadline=None)
@given(*SLICE, st.lists(st.floats(0.0, 0.1), min_size=3, max_size=3), st.booleans())
def test_slice_bound_covers_every_instant(walkers, centre, velocity, offset, slice_s, phases, per_human):
    """Inside a slice its own bound covers every instant; near its ends, it or its neighbour's does.

    A path's slices are contiguous (segments follow one another; the committed prefix comes
    before the window), so the slice before and the one after are always queried too.
    """
    risk = S.SteppedRisk(walkers, dt=0.1, reach=CFG.human_speed_mps, phases=phases[: len(walkers)])
    t_mid = S.T0 + offset
    pos, vel = robot_box(centre, velocity)
    times = t_mid + np.array([-slice_s, 0.0, slice_s])
    three = pos + vel * (times - t_mid)[:, None]
    before, bound, after = query_risk(risk, three, times, np.full(3, slice_s), HALF, 0.4, CFG, np.repeat(vel, 3, 0),
                                      risk.per_human if per_human else None)
    ts = t_mid + np.linspace(-slice_s / 2, slice_s / 2, 201)
    steps = np.concatenate([np.round((ts - S.T0 - phase) / 0.1) * 0.1 + S.T0 + phase for phase in phases])
    ts = np.unique(np.concatenate([ts, steps, steps - 1e-6, steps + 1e-6]))  # at and just off the step instants
    ts = ts[(ts >= t_mid - slice_s / 2) & (ts <= t_mid + slice_s / 2)]
    xy = pos[0, :2] + vel[0, :2] * (ts - t_mid)[:, None]
    pointwise = risk(xy, ts, HALF[:2] + CFG.human_radius_m)
    inside = np.abs(ts - t_mid) < slice_s / 2 - PROBE_INSET_S
    assert bound >= pointwise[inside].max(initial=0.0) - 1e-9
    assert max(before, bound, after) >= pointwise.max() - 1e-9


@settings(max_examples=200, deadline=None)
@given(*SLICE, st.floats(0.0, 0.1), st.booleans())
def test_standing_bound_covers_a_human_held_where_they_are_now(walkers, centre, velocity, offset, slice_s,
                                                                t_ref_offset, per_human):
    """The escape's second hypothesis: humans stay at their distribution of t_ref; only the robot moves.

    Probe and reference share the time t_ref (on a step or between two), so what is checked
    is the robot's motion within the slice, not the predictor's time behaviour.
    """
    risk = S.SteppedRisk(walkers, dt=0.1, reach=CFG.human_speed_mps)
    t_ref = S.T0 + t_ref_offset
    t_mid = t_ref + offset
    pos, vel = robot_box(centre, velocity)
    bound = query_risk(risk, pos, np.array([t_mid]), np.array([slice_s]), HALF, 0.4, CFG, vel,
                       risk.per_human if per_human else None, held_at=t_ref)[0]
    ts = t_mid + np.linspace(-slice_s / 2, slice_s / 2, 201)
    xy = pos[0, :2] + vel[0, :2] * (ts - t_mid)[:, None]
    held = risk(xy, np.full(ts.size, t_ref), HALF[:2] + CFG.human_radius_m)
    assert bound >= held.max() - 1e-9
