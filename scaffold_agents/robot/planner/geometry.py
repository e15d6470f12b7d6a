"""Exact continuous-time collision tests for straight segments (numba kernels).

Every robot is an axis-aligned box around its reference: half-widths
``h = TEB + body radius`` (the ball of the body inside the TEB box is covered
by the box grown by the radius). Two boxes overlap iff they overlap on every
axis at once, so all tests below are per-axis interval arithmetic and exact.

Static test. A segment ``p(s) = p0 + s (p1 - p0)``, ``s in [0, 1]``, hits an
obstacle box ``[lo, hi]`` grown by ``H`` iff the open slabs
``lo_a - H_a < p_a(s) < hi_a + H_a`` share an ``s`` on all three axes (the
slab method). The arena is convex, so a segment stays inside it iff both ends
do; the floor is exempt only for vertical motion on a pad (take-off, landing).

Moving-box test. A peer's possible positions are a box ``[L(t), U(t)]`` whose
corners are piecewise linear in time (its plan, its age inflation, its
growing reachable set). Grown by the combined half-widths ``H``, it overlaps
our box centred at the linear ``p(t)`` iff on each axis

    f1(t) = p_a(t) - L_a(t) + H_a > 0   and   f2(t) = U_a(t) + H_a - p_a(t) > 0.

Between consecutive breakpoints every f is linear, so ``{f > 0}`` is an
interval found from its end values; the segment collides iff the six
intervals share a point. Splitting at the breakpoints makes this exact in
continuous time, not sampled.

All times in these kernels are seconds relative to the cycle's ``t_now``; ``ob`` is the
moving obstacles' :class:`~.obstacle_map.ObstacleArrays`.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _clip_open(lo_s: float, hi_s: float, a: float, b: float) -> tuple[float, float]:
    # {s in [0, 1]: a + (b - a) s > 0} intersected with (lo_s, hi_s)
    if a > 0.0 and b > 0.0:
        return lo_s, hi_s
    if a <= 0.0 and b <= 0.0:
        return 1.0, 0.0
    r = a / (a - b)
    if a > 0.0:
        return lo_s, min(hi_s, r)
    return max(lo_s, r), hi_s


@njit(cache=True)
def segment_hits_static(p0, p1, half_width, arena_lo, arena_hi, boxes, floor_exempt):
    """True if the box of half-widths ``half_width`` swept along p0 -> p1 leaves the arena or enters a box."""
    for a in range(3):
        lo = arena_lo[a] + half_width[a]
        hi = arena_hi[a] - half_width[a]
        if a == 2 and floor_exempt:
            lo = arena_lo[2] - 1e9
        if p0[a] < lo - 1e-12 or p0[a] > hi + 1e-12 or p1[a] < lo - 1e-12 or p1[a] > hi + 1e-12:
            return True
    for b in range(boxes.shape[0]):
        # the ends first: float rounding must not lose a sliver that contains an end point
        end_inside = True
        for q in (p0, p1):
            end_inside = True
            for a in range(3):
                if not (boxes[b, 0, a] - half_width[a] < q[a] < boxes[b, 1, a] + half_width[a]):
                    end_inside = False
                    break
            if end_inside:
                return True
        lo_s = 0.0
        hi_s = 1.0
        hit = True
        for a in range(3):
            blo = boxes[b, 0, a] - half_width[a]
            bhi = boxes[b, 1, a] + half_width[a]
            if p0[a] == p1[a]:
                if not (blo < p0[a] < bhi):
                    hit = False
                    break
                continue
            # p_a(s) - blo > 0 and bhi - p_a(s) > 0
            lo_s, hi_s = _clip_open(lo_s, hi_s, p0[a] - blo, p1[a] - blo)
            lo_s, hi_s = _clip_open(lo_s, hi_s, bhi - p0[a], bhi - p1[a])
            if lo_s >= hi_s:
                hit = False
                break
        if hit:
            return True
    return False


@njit(cache=True)
def box_at(ob_ts, ob_lo, ob_hi, start, count, t, out_lo, out_hi):
    """Interpolate obstacle corners at time t (constant before the first and after the last breakpoint)."""
    if count == 1 or t <= ob_ts[start]:
        for a in range(3):
            out_lo[a] = ob_lo[start, a]
            out_hi[a] = ob_hi[start, a]
        return
    last = start + count - 1
    if t >= ob_ts[last]:
        for a in range(3):
            out_lo[a] = ob_lo[last, a]
            out_hi[a] = ob_hi[last, a]
        return
    j = start + np.searchsorted(ob_ts[start : start + count], t, side="right") - 1
    w = (t - ob_ts[j]) / (ob_ts[j + 1] - ob_ts[j])
    for a in range(3):
        out_lo[a] = ob_lo[j, a] + w * (ob_lo[j + 1, a] - ob_lo[j, a])
        out_hi[a] = ob_hi[j, a] + w * (ob_hi[j + 1, a] - ob_hi[j, a])


@njit(cache=True)
def _piece_hits(ua, ub, t0, t1, p0, p1, ob_ts, ob_lo, ob_hi, start, count, H, lo_a, hi_a, lo_b, hi_b):
    # own positions at ua and ub
    span = t1 - t0
    box_at(ob_ts, ob_lo, ob_hi, start, count, ua, lo_a, hi_a)
    box_at(ob_ts, ob_lo, ob_hi, start, count, ub, lo_b, hi_b)
    lo_s = 0.0
    hi_s = 1.0
    point = ub - ua <= 1e-12
    inside_a = True
    inside_b = True
    for a in range(3):
        if span > 0.0:
            pa = p0[a] + (p1[a] - p0[a]) * (ua - t0) / span
            pb = p0[a] + (p1[a] - p0[a]) * (ub - t0) / span
        else:
            pa = p0[a]
            pb = p0[a]
        f1a = pa - lo_a[a] + H[a]
        f2a = hi_a[a] + H[a] - pa
        if point:
            if f1a <= 0.0 or f2a <= 0.0:
                return False
            continue
        f1b = pb - lo_b[a] + H[a]
        f2b = hi_b[a] + H[a] - pb
        inside_a = inside_a and f1a > 0.0 and f2a > 0.0
        inside_b = inside_b and f1b > 0.0 and f2b > 0.0
        lo_s, hi_s = _clip_open(lo_s, hi_s, f1a, f1b)
        lo_s, hi_s = _clip_open(lo_s, hi_s, f2a, f2b)
    return lo_s < hi_s or inside_a or inside_b


@njit(cache=True)
def segment_hits_moving_box(t0, t1, p0, p1, o, ob, scratch):
    """True if own box moving linearly p0 (at t0) -> p1 (at t1) overlaps moving obstacle ``o`` at some time."""
    u0 = max(t0, ob.ta[o])
    u1 = min(t1, ob.tb[o])
    if u0 > u1:
        return False
    start = ob.start[o]
    count = ob.n_breaks[o]
    lo_a = scratch[0]
    hi_a = scratch[1]
    lo_b = scratch[2]
    hi_b = scratch[3]
    H = ob.H[o]
    ts = ob.ts[start : start + count]
    i = np.searchsorted(ts, u0, side="right")
    a = u0
    while True:
        if i < count and ts[i] < u1:
            b = ts[i]
        else:
            b = u1
        if _piece_hits(a, b, t0, t1, p0, p1, ob.ts, ob.lo, ob.hi, start, count, H, lo_a, hi_a, lo_b, hi_b):
            return True
        if b >= u1:
            return False
        a = b
        i += 1


@njit(cache=True)
def obstacle_step_bounds(t0, t1, ob, active, bb, scratch):
    """For every obstacle: is it active on [t0, t1], and the box (grown by H) it covers there."""
    n = ob.ta.shape[0]
    ob_ts, ob_lo, ob_hi, ob_H = ob.ts, ob.lo, ob.hi, ob.H
    lo = scratch[0]
    hi = scratch[1]
    for o in range(n):
        u0 = max(t0, ob.ta[o])
        u1 = min(t1, ob.tb[o])
        if u0 > u1:
            active[o] = False
            continue
        active[o] = True
        start = ob.start[o]
        count = ob.n_breaks[o]
        box_at(ob_ts, ob_lo, ob_hi, start, count, u0, lo, hi)
        for a in range(3):
            bb[o, 0, a] = lo[a]
            bb[o, 1, a] = hi[a]
        box_at(ob_ts, ob_lo, ob_hi, start, count, u1, lo, hi)
        for a in range(3):
            bb[o, 0, a] = min(bb[o, 0, a], lo[a])
            bb[o, 1, a] = max(bb[o, 1, a], hi[a])
        ts = ob_ts[start : start + count]
        i = np.searchsorted(ts, u0, side="right")
        while i < count and ts[i] < u1:
            for a in range(3):
                bb[o, 0, a] = min(bb[o, 0, a], ob_lo[start + i, a])
                bb[o, 1, a] = max(bb[o, 1, a], ob_hi[start + i, a])
            i += 1
        for a in range(3):
            bb[o, 0, a] -= ob_H[o, a]
            bb[o, 1, a] += ob_H[o, a]


@njit(cache=True)
def segment_blocked(t0, t1, p0, p1, active, bb, ob, scratch):
    """True if the segment hits any active obstacle (bounding-box rejection first, then exact)."""
    for o in range(active.shape[0]):
        if not active[o]:
            continue
        separate = False
        for a in range(3):
            mn = min(p0[a], p1[a])
            mx = max(p0[a], p1[a])
            if mx <= bb[o, 0, a] or mn >= bb[o, 1, a]:
                separate = True
                break
        if separate:
            continue
        if segment_hits_moving_box(t0, t1, p0, p1, o, ob, scratch):
            return True
    return False
