"""Time-expanded search: an exact minimum-time wavefront with "wait" (numba kernels).

The graph. Nodes are lattice nodes (:mod:`.lattice`) plus a few *special*
nodes off the lattice: the start, the take-off column above it and the
landing column above the goal (vertical steps of one resolution, the last
one shorter). Layer ``k`` is time ``t_k``; an edge joins node ``u`` at
``t_k`` to node ``w`` at ``t_{k+1}`` when ``|w - u|_inf <= v_p (t_{k+1} - t_k)``
and the straight segment between them is free in continuous time (static
test, then the exact moving-box test against every peer obstacle active on
``[t_k, t_{k+1}]``).

Phase 1, the first few layers (the human-prediction window, at least one
layer): an explicit layered graph around the start (:func:`window_dp`). It
keeps two labels per node: reachable with every sample's human risk <= P_th
(the plan), and the least *exposure* ``sum (risk - P_th)^+ dt`` of any path
(the escape when the first label is empty). The first step may be shorter
than ``dt``: it ends where the previous plan reaches its next lattice node,
so replanning every cycle keeps the grid's rhythm instead of starting a full
step from mid-edge each time.

Phase 2, the rest (:func:`wavefront`): breadth-first over layers of the
time-expanded lattice, which is exactly time-varying A* with unit costs and a
zero heuristic, but vectorized: the set of nodes reachable at ``t_k`` is a
bitset (64 x-cells per word), and each layer is 27 (9 when planar) masked
shifts of it. Nodes whose moves might touch a peer obstacle during the layer
(a conservative zone around each obstacle's box) are taken out of the bulk
shift and expanded one move at a time with the exact test. The first layer at
which the goal is reached *and* hovering there is free forever is the
minimum arrival time; a parent walk back through the stored layers gives the
path. Once nothing changes any more (every peer plan ended, growth capped)
and a layer equals the previous one, the goal is unreachable: the search
stops with that answer instead of running out the clock.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from scaffold_agents.robot.planner.geometry import (
    obstacle_step_bounds,
    segment_blocked,
    segment_hits_moving_box,
)

FOUND, UNREACHABLE, TIMEOUT = 0, 1, 2

_ONE = np.uint64(1)
_S1 = np.uint64(1)
_S63 = np.uint64(63)


class SearchGraph(NamedTuple):
    """Phase 2's graph as the kernels read it: the lattice, its static moves, the special nodes and edges.

    Node ids: lattice nodes ``(l * ny + iy) * nx + ix`` first, then the special nodes.
    """

    nx: int
    ny: int
    x0: float
    y0: float
    levels: np.ndarray  # (nz,) z of each flight level
    res: float
    bits: np.ndarray  # (27, nz, ny, words) uint64: move d statically free from the node (lattice.StaticMap)
    ok: np.ndarray  # (nz, ny, nx, 27) uint8: the same, one entry per node
    dirs: np.ndarray  # (27, 3) int64: the moves (lattice.DIRECTIONS)
    sp_pos: np.ndarray  # (M, 3) positions of the special nodes
    e_src: np.ndarray  # (E,) special edges (any edge that has a special end), statically free
    e_dst: np.ndarray  # (E,)
    goal_id: int


@njit(cache=True)
def hover_free(p, t_from, ob, scratch):
    """True if holding p from t_from on never meets an obstacle (checked to where each one stops changing)."""
    return hover_free_until(p, t_from, np.inf, ob, scratch)


@njit(cache=True)
def hover_free_until(p, t_from, t_until, ob, scratch):
    """True if holding p on [t_from, t_until] meets no obstacle (t_until = inf: forever)."""
    for o in range(ob.ta.shape[0]):
        if ob.tb[o] < t_from or ob.ta[o] > t_until:
            continue
        last = ob.ts[ob.start[o] + ob.n_breaks[o] - 1]
        u_end = max(last, ob.ta[o], t_from) + 1.0
        u_end = min(u_end, ob.tb[o], t_until)
        if segment_hits_moving_box(t_from, u_end, p, p, o, ob, scratch):
            return False
    return True


@njit(cache=True)
def window_dp(node_pos, e_src, e_dst, e_static, e_reach, risk, exposure, p_th, start_v, t_layers, ob, e_kept):
    """Phase 1 over layers 0..K: (strict reach, strict parent edge, least exposure, its parent edge).

    A node's strict parent is the first edge that reaches it. ``e_kept[k, e]`` marks the
    edges that continue the previous plan in layer k; they go first, so an unchanged plan
    stays unchanged (no dithering inside the window), then the rest in the given order.
    """
    K = t_layers.shape[0] - 1
    V = node_pos.shape[0]
    E = e_src.shape[0]
    n_ob = ob.ta.shape[0]
    reach = np.zeros((K + 1, V), dtype=np.uint8)
    parent = -np.ones((K + 1, V), dtype=np.int64)
    best = np.full((K + 1, V), np.inf)
    best_parent = -np.ones((K + 1, V), dtype=np.int64)
    reach[0, start_v] = 1
    best[0, start_v] = 0.0
    active = np.zeros(n_ob, dtype=np.bool_)
    bb = np.zeros((n_ob, 2, 3))
    scratch = np.zeros((4, 3))
    for k in range(K):
        t0 = t_layers[k]
        t1 = t_layers[k + 1]
        obstacle_step_bounds(t0, t1, ob, active, bb, scratch)
        for i in range(2 * E):
            e = i if i < E else i - E
            if (i < E) != (e_kept[k, e] == 1):
                continue
            if e_static[e] == 0 or e_reach[k, e] == 0:
                continue
            s = e_src[e]
            if reach[k, s] == 0 and best[k, s] == np.inf:
                continue
            d = e_dst[e]
            strict = reach[k, s] == 1 and risk[k, e] <= p_th and reach[k + 1, d] == 0
            cost = best[k, s] + exposure[k, e]
            improves = cost < best[k + 1, d]
            if not strict and not improves:
                continue
            if segment_blocked(t0, t1, node_pos[s], node_pos[d], active, bb, ob, scratch):
                continue
            if strict:
                reach[k + 1, d] = 1
                parent[k + 1, d] = e
            if improves:
                best[k + 1, d] = cost
                best_parent[k + 1, d] = e
    return reach, parent, best, best_parent


@njit(cache=True, inline="always")
def _cell(node, nx, ny):
    """(level, iy, ix) of a lattice node id."""
    l = node // (nx * ny)
    rest = node - l * nx * ny
    iy = rest // nx
    return l, iy, rest - iy * nx


@njit(cache=True)
def _is_set(R_lat, R_sp, k, node, nx, ny, n_lat):
    if node < n_lat:
        l, iy, ix = _cell(node, nx, ny)
        return (R_lat[k, l, iy, ix // 64] >> np.uint64(ix % 64)) & _ONE == _ONE
    return R_sp[k, node - n_lat] == 1


@njit(cache=True)
def _set(R_lat, R_sp, k, node, nx, ny, n_lat):
    if node < n_lat:
        l, iy, ix = _cell(node, nx, ny)
        R_lat[k, l, iy, ix // 64] |= _ONE << np.uint64(ix % 64)
    else:
        R_sp[k, node - n_lat] = 1


@njit(cache=True)
def _blocked(lat_block, sp_block, node, nx, ny, n_lat):
    if node < n_lat:
        l, iy, ix = _cell(node, nx, ny)
        return (lat_block[l, iy, ix // 64] >> np.uint64(ix % 64)) & _ONE == _ONE
    return sp_block[node - n_lat] == 1


@njit(cache=True)
def _position(node, nx, ny, n_lat, x0, y0, levels, res, sp_pos, out):
    if node < n_lat:
        l, iy, ix = _cell(node, nx, ny)
        out[0] = x0 + ix * res
        out[1] = y0 + iy * res
        out[2] = levels[l]
    else:
        out[0] = sp_pos[node - n_lat, 0]
        out[1] = sp_pos[node - n_lat, 1]
        out[2] = sp_pos[node - n_lat, 2]


@njit(cache=True)
def _mark_zones(Z, active, bb, x0, y0, levels, res, nx, ny):
    Z[:] = 0
    nz = levels.shape[0]
    for o in range(active.shape[0]):
        if not active[o]:
            continue
        # a move from node p stays inside p +- res: only nodes within res of the box can touch it
        ix0 = max(0, int(np.ceil((bb[o, 0, 0] - res - x0) / res - 1e-9)))
        ix1 = min(nx - 1, int(np.floor((bb[o, 1, 0] + res - x0) / res + 1e-9)))
        iy0 = max(0, int(np.ceil((bb[o, 0, 1] - res - y0) / res - 1e-9)))
        iy1 = min(ny - 1, int(np.floor((bb[o, 1, 1] + res - y0) / res + 1e-9)))
        if ix1 < ix0 or iy1 < iy0:
            continue
        for l in range(nz):
            if levels[l] + res <= bb[o, 0, 2] or levels[l] - res >= bb[o, 1, 2]:
                continue
            for iy in range(iy0, iy1 + 1):
                for ix in range(ix0, ix1 + 1):
                    Z[l, iy, ix // 64] |= _ONE << np.uint64(ix % 64)


# Over 80 lines, on purpose: the compiled search loop over the time layers. Split into stages (bulk shifts, exact
# zone moves, special edges, blocks, stop tests) it gave the same answers but ran 1.2x (one plain call per stage
# and layer) to 1.3x (inlined stages) slower on the planning bench's own calls (issue 19, A/B in one process).
@njit(cache=True)
def wavefront(g, ob, t_static, dt, tg0, k1, k_max, R_lat, R_sp, lat_block, sp_block):  # noqa: C901 (see above)
    """Phase 2 over ``g`` (:class:`SearchGraph`) from layer k1 (already filled in R_lat / R_sp) on.

    Returns (status, layer). ``lat_block`` (nz, ny, words) / ``sp_block`` (M,): nodes no layer
    may hold (past the prediction window, the places the humans' last predicted distribution
    makes unsafe). ``t_static``: after it no obstacle changes any more.
    """
    # locals, as the loops read them (a tuple field read inside the loops costs speed)
    nx, ny, x0, y0, levels, res = g.nx, g.ny, g.x0, g.y0, g.levels, g.res
    sbits, sok, dirs, sp_pos, e_src, e_dst, goal_id = g.bits, g.ok, g.dirs, g.sp_pos, g.e_src, g.e_dst, g.goal_id
    nz = levels.shape[0]
    n_lat = nx * ny * nz
    W = R_lat.shape[3]
    n_ob = ob.ta.shape[0]
    Z = np.zeros((nz, ny, W), dtype=np.uint64)
    src = np.zeros(W, dtype=np.uint64)
    active = np.zeros(n_ob, dtype=np.bool_)
    bb = np.zeros((n_ob, 2, 3))
    scratch = np.zeros((4, 3))
    p0 = np.empty(3)
    p1 = np.empty(3)
    goal = np.empty(3)
    _position(goal_id, nx, ny, n_lat, x0, y0, levels, res, sp_pos, goal)
    for k in range(k1, k_max + 1):
        t0 = tg0 + k * dt
        if (_is_set(R_lat, R_sp, k, goal_id, nx, ny, n_lat)
                and not _blocked(lat_block, sp_block, goal_id, nx, ny, n_lat)):
            if hover_free(goal, t0, ob, scratch):
                return FOUND, k
        if k == k_max:
            break
        t1 = t0 + dt
        obstacle_step_bounds(t0, t1, ob, active, bb, scratch)
        _mark_zones(Z, active, bb, x0, y0, levels, res, nx, ny)
        # bulk: every reachable node outside the zones, every statically free move, as word shifts
        for d in range(27):
            dx = dirs[d, 0]
            dy = dirs[d, 1]
            dz = dirs[d, 2]
            if nz == 1 and dz != 0:
                continue
            for l in range(nz):
                tl = l + dz
                if tl < 0 or tl >= nz:
                    continue
                for iy in range(ny):
                    ty = iy + dy
                    if ty < 0 or ty >= ny:
                        continue
                    nonzero = np.uint64(0)
                    for w in range(W):
                        src[w] = R_lat[k, l, iy, w] & sbits[d, l, iy, w] & ~Z[l, iy, w]
                        nonzero |= src[w]
                    if nonzero == 0:
                        continue
                    if dx == 0:
                        for w in range(W):
                            R_lat[k + 1, tl, ty, w] |= src[w]
                    elif dx == 1:
                        for w in range(W):
                            v = src[w] << _S1
                            if w > 0:
                                v |= src[w - 1] >> _S63
                            R_lat[k + 1, tl, ty, w] |= v
                    else:
                        for w in range(W):
                            v = src[w] >> _S1
                            if w < W - 1:
                                v |= src[w + 1] << _S63
                            R_lat[k + 1, tl, ty, w] |= v
        # zones: one move at a time, exact
        for l in range(nz):
            for iy in range(ny):
                for w in range(W):
                    m = R_lat[k, l, iy, w] & Z[l, iy, w]
                    if m == 0:
                        continue
                    for b in range(64):
                        if (m >> np.uint64(b)) & _ONE == 0:
                            continue
                        ix = w * 64 + b
                        p0[0] = x0 + ix * res
                        p0[1] = y0 + iy * res
                        p0[2] = levels[l]
                        for d in range(27):
                            if sok[l, iy, ix, d] == 0:
                                continue
                            tx = ix + dirs[d, 0]
                            ty = iy + dirs[d, 1]
                            tl = l + dirs[d, 2]
                            if (R_lat[k + 1, tl, ty, tx // 64] >> np.uint64(tx % 64)) & _ONE == _ONE:
                                continue
                            p1[0] = x0 + tx * res
                            p1[1] = y0 + ty * res
                            p1[2] = levels[tl]
                            if not segment_blocked(t0, t1, p0, p1, active, bb, ob, scratch):
                                R_lat[k + 1, tl, ty, tx // 64] |= _ONE << np.uint64(tx % 64)
        # special nodes: explicit edges, exact
        for e in range(e_src.shape[0]):
            s = e_src[e]
            g = e_dst[e]
            if not _is_set(R_lat, R_sp, k, s, nx, ny, n_lat) or _is_set(R_lat, R_sp, k + 1, g, nx, ny, n_lat):
                continue
            _position(s, nx, ny, n_lat, x0, y0, levels, res, sp_pos, p0)
            _position(g, nx, ny, n_lat, x0, y0, levels, res, sp_pos, p1)
            if not segment_blocked(t0, t1, p0, p1, active, bb, ob, scratch):
                _set(R_lat, R_sp, k + 1, g, nx, ny, n_lat)
        for l in range(nz):
            for iy in range(ny):
                for w in range(W):
                    R_lat[k + 1, l, iy, w] &= ~lat_block[l, iy, w]
        for j in range(R_sp.shape[1]):
            if sp_block[j]:
                R_sp[k + 1, j] = 0
        # nothing reachable any more (a growing obstacle swallowed every node): out of reach for good
        empty = True
        for l in range(nz):
            for iy in range(ny):
                for w in range(W):
                    if R_lat[k + 1, l, iy, w] != 0:
                        empty = False
        for j in range(R_sp.shape[1]):
            if R_sp[k + 1, j] != 0:
                empty = False
        if empty:
            return UNREACHABLE, k + 1
        # nothing will change any more and nothing changed: the goal is out of reach
        if t0 >= t_static:
            same = True
            for l in range(nz):
                for iy in range(ny):
                    for w in range(W):
                        if R_lat[k + 1, l, iy, w] != R_lat[k, l, iy, w]:
                            same = False
            for j in range(R_sp.shape[1]):
                if R_sp[k + 1, j] != R_sp[k, j]:
                    same = False
            if same:
                return UNREACHABLE, k + 1
    return TIMEOUT, k_max


# One loop on purpose: with its special-edge step as a separate per-layer call it gave the same paths but ran 2x
# slower on the planning bench's own calls (issue 19, A/B in one process).
@njit(cache=True)
def backtrack(g, ob, dt, tg0, k1, K, start_pos, R_lat, R_sp, previous):
    """Node ids for layers k1..K of one minimum-time path ending at ``g.goal_id``.

    ``previous`` (K + 1, 3): where the previous plan is at each layer's time (NaN where
    unknown). Among equally fast paths the one that stays on it wins, so a robot does
    not dither between equivalent routes from one cycle to the next.

    Among valid predecessors it avoids going back the way it came (a wait in
    disguise), prefers moving over waiting (so waits come early, before setting
    off), then keeping the previous move's direction, then the node nearest the
    straight line from the start: straight runs, few turns.
    """
    nx, ny, x0, y0, levels, res = g.nx, g.ny, g.x0, g.y0, g.levels, g.res
    sok, dirs, sp_pos, e_src, e_dst, goal_id = g.ok, g.dirs, g.sp_pos, g.e_src, g.e_dst, g.goal_id
    nz = levels.shape[0]
    n_lat = nx * ny * nz
    n_ob = ob.ta.shape[0]
    path = np.empty(K - k1 + 1, dtype=np.int64)
    path[K - k1] = goal_id
    cur = goal_id
    active = np.zeros(n_ob, dtype=np.bool_)
    bb = np.zeros((n_ob, 2, 3))
    scratch = np.zeros((4, 3))
    p0 = np.empty(3)
    p1 = np.empty(3)
    last_move = np.zeros(3)
    have_move = False
    for k in range(K - 1, k1 - 1, -1):
        t0 = tg0 + k * dt
        t1 = t0 + dt
        obstacle_step_bounds(t0, t1, ob, active, bb, scratch)
        _position(cur, nx, ny, n_lat, x0, y0, levels, res, sp_pos, p1)
        best = -1
        best_score = np.inf
        if cur < n_lat:
            l, iy, ix = _cell(cur, nx, ny)
            for d in range(27):
                sx = ix - dirs[d, 0]
                sy = iy - dirs[d, 1]
                sl = l - dirs[d, 2]
                if sx < 0 or sx >= nx or sy < 0 or sy >= ny or sl < 0 or sl >= nz:
                    continue
                if sok[sl, sy, sx, d] == 0:
                    continue
                pred = (sl * ny + sy) * nx + sx
                if not _is_set(R_lat, R_sp, k, pred, nx, ny, n_lat):
                    continue
                _position(pred, nx, ny, n_lat, x0, y0, levels, res, sp_pos, p0)
                score = (_score(p0, p1, last_move, have_move, start_pos)
                         - _kept(p0, previous, k) - _kept(p0, previous, k))
                if score >= best_score:
                    continue
                if segment_blocked(t0, t1, p0, p1, active, bb, ob, scratch):
                    continue
                best = pred
                best_score = score
        for e in range(e_src.shape[0]):
            if e_dst[e] != cur:
                continue
            pred = e_src[e]
            if not _is_set(R_lat, R_sp, k, pred, nx, ny, n_lat):
                continue
            _position(pred, nx, ny, n_lat, x0, y0, levels, res, sp_pos, p0)
            score = _score(p0, p1, last_move, have_move, start_pos) - _kept(p0, previous, k)
            if score >= best_score:
                continue
            if segment_blocked(t0, t1, p0, p1, active, bb, ob, scratch):
                continue
            best = pred
            best_score = score
        if best < 0:  # cannot happen when the forward pass was exact; the caller checks
            path[:] = -1
            return path
        _position(best, nx, ny, n_lat, x0, y0, levels, res, sp_pos, p0)
        for a in range(3):
            last_move[a] = p1[a] - p0[a]
        have_move = True
        path[k - k1] = best
        cur = best
    return path


@njit(cache=True)
def _kept(p0, previous, k):
    # dominates every other preference (waiting included): the previous plan stands unless it got slower
    if k >= previous.shape[0]:
        return 0.0
    for a in range(3):
        if not abs(p0[a] - previous[k, a]) <= 1e-6:
            return 0.0
    return 100.0


@njit(cache=True)
def _score(p0, p1, last_move, have_move, start_pos):
    # never back and forth (that is a wait in disguise, and a jerky one), then waiting last,
    # then keeping the direction, then staying near the straight line start -> p1
    turn = 0.0
    wait = 10.0
    reverse = 30.0 if have_move else 0.0
    for a in range(3):
        step = p1[a] - p0[a]
        if have_move and abs(step - last_move[a]) > 1e-9:
            turn = 1.0
        if abs(step) > 1e-12:
            wait = 0.0
        if abs(step + last_move[a]) > 1e-9:
            reverse = 0.0
    if wait > 0.0:
        reverse = 0.0
    seg2 = 0.0
    dot = 0.0
    for a in range(3):
        seg2 += (p1[a] - start_pos[a]) ** 2
        dot += (p0[a] - start_pos[a]) * (p1[a] - start_pos[a])
    u = 0.0 if seg2 <= 1e-18 else min(1.0, max(0.0, dot / seg2))
    d2 = 0.0
    for a in range(3):
        d2 += (p0[a] - start_pos[a] - u * (p1[a] - start_pos[a])) ** 2
    return reverse + wait + 0.3 * turn + np.sqrt(d2)
