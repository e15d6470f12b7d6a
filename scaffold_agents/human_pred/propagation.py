"""Forward occupancy: push probability mass through the Boltzmann policy, on the grid.

One step of a chain (beta, theta) moves the mass ``p[x]`` of a cell by every
action ``u`` with probability ``P(u | x; beta, theta)``, at a walking speed
drawn from the chain's speed mixture. A move of ``l e_u`` is rarely a whole
number of cells, so it is split bilinearly over the four cells around the
exact landing point; this keeps the mean displacement exact and the mass
non-negative (the price is some numerical spread, which only widens the
prediction). Summed over actions and speeds this gives, per source cell, a
stencil of ``(2R + 1)^2`` neighbour weights, ``R = ceil(l_max / h)`` over the
speed classes the chains use (1 up to one cell per step, 2 when a run is in use):

    p_{k+1}[x + o] += p_k[x] T_c[x, o],   sum_o T_c[x, o] = 1.

The stencils are built for the prediction window from the stored policy
(:func:`_window_stencils`); weight that would land in a blocked cell stays in
the source cell, so mass never enters an obstacle or leaves the arena. All
chains are propagated together (:func:`propagate`), each with its initial mass
already multiplied by its posterior weight, so the mixture is a plain sum.
Mass that would cross the window's edge is counted in ``leaked`` instead of
being dropped silently (with a window of ``R * steps`` cells it is 0 up to the
initial split; the predictor runs walkers on such a square inside its window,
and only a run's 5 x 5 stencil can reach the window's edge). :func:`add_reach_disc` and :func:`heading_wander` add the
two non-chain parts of a prediction; :func:`summed_area_tables` prepares the
grids for O(1) box queries.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# The heading wander and the speed stretch leave a cell's mass where it is below this.
# What that can change: a box query by at most (cells in the box) x 2e-6 (two passes, a
# 20 x 20 cell box: 8e-4, against P_th >= 0.01), a credible set by the mass of all such
# cells (about 2e-5 a step on the paper scenario). It halves the cells spread (paper
# scenario: 334 cells a step hold more than 1e-10, 182 more than 1e-6).
SPREAD_MIN_MASS = 1e-6


def bilinear_split(displacement: np.ndarray, resolution: float) -> tuple[np.ndarray, np.ndarray]:
    """Split moves (A, 2) in metres into 4 integer cell offsets each.

    Returns ``offsets`` (A, 4, 2) int and ``weights`` (A, 4): the landing point
    ``x + d`` is shared by the cells around it in proportion to the opposite area.
    """
    cells = np.asarray(displacement, dtype=np.float64) / resolution
    base = np.floor(cells + 1e-12).astype(np.int64)
    frac = np.clip(cells - base, 0.0, 1.0)
    offsets = np.empty((len(cells), 4, 2), dtype=np.int64)
    weights = np.empty((len(cells), 4), dtype=np.float64)
    for k, (di, dj) in enumerate(((0, 0), (1, 0), (0, 1), (1, 1))):
        offsets[:, k, 0] = base[:, 0] + di
        offsets[:, k, 1] = base[:, 1] + dj
        wx = frac[:, 0] if di else 1.0 - frac[:, 0]
        wy = frac[:, 1] if dj else 1.0 - frac[:, 1]
        weights[:, k] = wx * wy
    return offsets, weights


def stencil_radius(offsets: np.ndarray) -> int:
    return int(np.max(np.abs(offsets))) if offsets.size else 0


def edge_cells(free: np.ndarray, radius: int) -> np.ndarray:
    """Free cells with a blocked or off-arena cell within ``radius`` (their stencils need care)."""
    padded = np.pad(free, radius, constant_values=False)
    blocked_near = np.zeros_like(free)
    nx, ny = free.shape
    for di in range(-radius, radius + 1):
        for dj in range(-radius, radius + 1):
            blocked_near |= ~padded[radius + di : radius + di + nx, radius + dj : radius + dj + ny]
    return free & blocked_near


def split_offsets(moves: np.ndarray, resolution: float) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear splits of every speed class's moves (V, A, 2): offsets (V, A, 4, 2) int, weights (V, A, 4)."""
    parts = [bilinear_split(m, resolution) for m in np.asarray(moves, dtype=np.float64)]
    return np.stack([o for o, _ in parts]), np.stack([w for _, w in parts])


def stencil_slots(offsets: np.ndarray, radius: int) -> np.ndarray:
    """Stencil entry (V, A, 4) of each share in a layout of radius R.

    Entry ``s`` is the cell shift ``(s // (2R + 1) - R, s % (2R + 1) - R)``. Offsets
    beyond R are clipped: a class that needs a larger radius must not be used with
    this layout (its share would land in the wrong cell).
    """
    side = 2 * radius + 1
    o = np.clip(offsets, -radius, radius)
    return ((o[..., 0] + radius) * side + (o[..., 1] + radius)).astype(np.int64)


@njit(cache=True)
def _window_stencils(policy, free, edge, chain_policy, speed_mix, slot, weight, i0, j0, size, radius):
    """Each chain's stencils over the window, flat with a ``radius`` ring (0 off the arena).

    ``policy`` (P, A, nx, ny) holds P(u | cell) per (beta, theta). A chain is one of
    them with a distribution ``speed_mix[c]`` (V,) over speed classes; class v's
    move u splits over stencil entries ``slot[v, u]`` with ``weight[v, u]`` (V, A, 4),
    so a chain's stencil entry s collects ``sum_u P(u | cell) sum_v mix_v weight``.
    Weight aimed at a blocked or off-arena cell stays at the source: the move is
    refused, the walker stays (only cells marked in ``edge``, which have such a
    neighbour, need the check).
    """
    n = chain_policy.shape[0]
    n_speeds = slot.shape[0]
    n_actions = policy.shape[1]
    nx = policy.shape[2]
    ny = policy.shape[3]
    side = 2 * radius + 1
    n_offsets = side * side
    centre = radius * side + radius
    pad = radius
    wp = size + 2 * pad
    local = np.zeros((n, n_offsets, wp * wp), dtype=np.float32)
    a_lo = max(0, -i0)
    a_hi = min(size, nx - i0)
    b_lo = max(0, -j0)
    b_hi = min(size, ny - j0)
    if a_hi <= a_lo or b_hi <= b_lo:
        return local
    count = b_hi - b_lo
    share = np.zeros((n_actions, n_offsets))
    for c in range(n):
        g = chain_policy[c]
        share[:, :] = 0.0
        for v in range(n_speeds):
            mv = speed_mix[c, v]
            if mv <= 0.0:
                continue
            for u in range(n_actions):
                for k in range(4):
                    share[u, slot[v, u, k]] += mv * weight[v, u, k]
        for u in range(n_actions):
            for s in range(n_offsets):
                w = np.float32(share[u, s])
                if w <= 1e-12:
                    continue
                for a in range(a_lo, a_hi):
                    start = (a + pad) * wp + pad + b_lo
                    out = local[c, s, start : start + count]
                    src = policy[g, u, i0 + a, j0 + b_lo : j0 + b_hi]
                    for b in range(count):
                        out[b] += w * src[b]
    for a in range(a_lo, a_hi):
        i = i0 + a
        for b in range(b_lo, b_hi):
            j = j0 + b
            if not edge[i, j]:
                continue
            idx = (a + pad) * wp + pad + b
            for s in range(n_offsets):
                if s == centre:
                    continue
                ti = i + s // side - radius
                tj = j + s % side - radius
                if not (0 <= ti < nx and 0 <= tj < ny and free[ti, tj]):
                    for c in range(n):
                        local[c, centre, idx] += local[c, s, idx]
                        local[c, s, idx] = 0.0
    return local


@njit(cache=True)
def _step(local, src, dst, start, end, side, radius, wp):
    """dst = one step of src for every chain, sources in the flat range [start, end)."""
    n = src.shape[0]
    count = end - start
    for c in range(n):
        dst[c, :] = 0.0
        for s in range(side * side):
            shift = (s // side - radius) * wp + (s % side - radius)
            # Slices so the loop index is provably in range (no wrap-around test: SIMD).
            out = dst[c, start + shift : start + shift + count]
            inp = src[c, start : start + count]
            weights = local[c, s, start : start + count]
            for idx in range(count):
                out[idx] += inp[idx] * weights[idx]


@njit(cache=True)
def _switch(planes, lo, hi, fraction):
    """Move ``fraction`` of every chain's mass in [lo, hi) to the last chain."""
    n = planes.shape[0]
    last = planes[n - 1, lo:hi]
    for c in range(n - 1):
        plane = planes[c, lo:hi]
        for idx in range(hi - lo):
            moved = plane[idx] * fraction
            plane[idx] -= moved
            last[idx] += moved


@njit(cache=True)
def propagate(policy, free, edge, chain_policy, speed_mix, slot, weight, i0, j0, initial, n_steps, radius, switch):
    """Occupancy (n_steps + 1, W, W) float32 and leaked mass (n_steps + 1,) of the mixture.

    The chains are (policy ``chain_policy[c]``, speed distribution ``speed_mix[c]``), see
    :func:`_window_stencils`; the window's cell (0, 0) is global cell (i0, j0); ``initial`` (n, W, W) is
    each chain's starting mass times its posterior weight. ``leaked[k]`` is the
    total mass that has left the window by step k.

    The hidden (beta, theta) may change while the prediction runs, as in the
    belief's own hidden-Markov model: after every step a fraction ``switch`` of
    each chain's mass moves to the last chain, which must walk the prior's
    mixture of all chains (so the first n - 1 chains are the selected ones).

    Each chain's plane is stored flat, with a ring of ``radius`` cells around the
    window, so a stencil offset (da, db) is one constant index shift and the inner
    loop is a single contiguous, vectorisable run over the occupied rows. Mass
    landing in the ring has left the window: it is counted in ``leaked`` and removed.
    """
    n = initial.shape[0]
    size = initial.shape[1]
    side = 2 * radius + 1
    pad = radius
    wp = size + 2 * pad
    occupancy = np.zeros((n_steps + 1, size, size), dtype=np.float32)
    leaked = np.zeros(n_steps + 1, dtype=np.float64)
    local = _window_stencils(policy, free, edge, chain_policy, speed_mix, slot, weight, i0, j0, size, radius)
    planes = np.zeros((2, n, wp * wp), dtype=np.float32)
    lo_i, hi_i, lo_j, hi_j = _seed_planes(initial, planes[0], occupancy[0], pad, wp)
    if hi_i < 0:
        return occupancy, leaked
    mixture = np.zeros((n_steps + 1, wp * wp), dtype=np.float32)
    lost = 0.0
    for k in range(1, n_steps + 1):
        dst = planes[k % 2]
        start = (lo_i + pad) * wp + lo_j + pad
        end = (hi_i + pad) * wp + hi_j + pad + 1
        _step(local, planes[(k - 1) % 2], dst, start, end, side, radius, wp)
        if switch > 0.0:
            _switch(dst, max(start - radius * wp - radius, 0), min(end + radius * wp + radius, wp * wp),
                    np.float32(switch))
        # Where mass may have landed: the old box grown by the stencil radius.
        lo_i, hi_i, lo_j, hi_j = lo_i - radius, hi_i + radius, lo_j - radius, hi_j + radius
        if lo_i < 0 or lo_j < 0 or hi_i > size - 1 or hi_j > size - 1:
            lost += _drop_ring(dst, lo_i, hi_i, lo_j, hi_j, size, pad, wp)
        lo_i, lo_j, hi_i, hi_j = max(lo_i, 0), max(lo_j, 0), min(hi_i, size - 1), min(hi_j, size - 1)
        _add_planes(dst, mixture[k], (lo_i + pad) * wp, (hi_i + pad + 1) * wp)
        leaked[k] = lost
    for k in range(1, n_steps + 1):
        for a in range(size):
            base = (a + pad) * wp + pad
            occupancy[k, a, :] = mixture[k, base : base + size]
    return occupancy, leaked


@njit(cache=True)
def _seed_planes(initial, plane0, occupancy0, pad, wp):
    """Each chain's starting mass into its padded flat plane; the occupied box (lo_i, hi_i, lo_j, hi_j),
    hi_i = -1 when there is no mass."""
    n, size = initial.shape[0], initial.shape[1]
    lo_i, hi_i, lo_j, hi_j = size, -1, size, -1
    for c in range(n):
        for a in range(size):
            for b in range(size):
                v = initial[c, a, b]
                if v != 0.0:
                    plane0[c, (a + pad) * wp + b + pad] = v
                    occupancy0[a, b] += v
                    lo_i = min(lo_i, a)
                    hi_i = max(hi_i, a)
                    lo_j = min(lo_j, b)
                    hi_j = max(hi_j, b)
    return lo_i, hi_i, lo_j, hi_j


@njit(cache=True)
def _drop_ring(dst, lo_i, hi_i, lo_j, hi_j, size, pad, wp):
    """Remove (and return) the mass that landed in the ring around the window, inside the landing box."""
    lost = 0.0
    for c in range(dst.shape[0]):
        for a in range(lo_i + pad, hi_i + pad + 1):
            for b in range(lo_j + pad, hi_j + pad + 1):
                if a < pad or a >= size + pad or b < pad or b >= size + pad:
                    lost += dst[c, a * wp + b]
                    dst[c, a * wp + b] = 0.0
    return lost


@njit(cache=True)
def _add_planes(planes, total, start, end):
    """The mixture: one contiguous sum per chain over the flat range [start, end) (the occupied rows)."""
    out = total[start:end]
    for c in range(planes.shape[0]):
        plane = planes[c, start:end]
        for idx in range(end - start):
            out[idx] += plane[idx]


@njit(cache=True)
def summed_area_tables(occupancy):
    """(S, W + 1, W + 1) float64 tables of (S, W, W) grids: ``T[k, a, b] = sum p_k[:a, :b]``.

    Prefix sums first down the rows (vector adds of whole rows), then along each
    row with the row index innermost, so no add waits for the previous one.
    """
    steps, nx, ny = occupancy.shape
    table = np.zeros((steps, nx + 1, ny + 1), dtype=np.float64)
    for k in range(steps):
        t = table[k]
        for a in range(nx):
            above = t[a, 1:]
            here = t[a + 1, 1:]
            cells = occupancy[k, a]
            for b in range(ny):
                here[b] = above[b] + cells[b]
        for b in range(ny):
            for a in range(1, nx + 1):
                t[a, b + 1] += t[a, b]
    return table


@njit(cache=True)
def add_reach_disc(occupancy, leaked, free, i0, j0, centre_a, centre_b, reach_cells_per_step, mass, fallback_a,
                   fallback_b):
    """Add ``mass`` over the free cells the human can reach by each step; the part off the window to ``leaked``.

    What a walker we know nothing about can do: any heading, any speed up to the
    reach. At step k the disc has radius ``R_k = reach_cells_per_step * k``
    cells around the observed point (``centre_a``, ``centre_b``, in window
    cell-centre coordinates) plus half a cell diagonal, so the human's own cell
    is always in it. The distance walked is taken uniform on [0, R_k] (speed
    uniform up to the reach) and the heading uniform: a free arena cell at distance
    r gets weight 1 / max(r, 1/2). The disc may reach past the window (a reach above
    the fastest class): the share of its free cells there is added to ``leaked[k]``.
    If every cell in the disc is blocked, the mass goes to the fallback (nearest
    free) cell.
    """
    steps = occupancy.shape[0]
    size = occupancy.shape[1]
    nx = free.shape[0]
    ny = free.shape[1]
    # Weight of every free arena cell in the largest disc's box (0 for blocked ones), once.
    r_max = reach_cells_per_step * (steps - 1) + 0.7072
    lo_a = int(np.floor(centre_a - r_max))
    hi_a = int(np.ceil(centre_a + r_max))
    lo_b = int(np.floor(centre_b - r_max))
    hi_b = int(np.ceil(centre_b + r_max))
    lo_a = max(lo_a, -i0)
    hi_a = min(hi_a, nx - 1 - i0)
    lo_b = max(lo_b, -j0)
    hi_b = min(hi_b, ny - 1 - j0)
    na = max(hi_a - lo_a + 1, 0)
    nb = max(hi_b - lo_b + 1, 0)
    dist2 = np.empty((na, nb))
    weight = np.zeros((na, nb))
    for a in range(na):
        for b in range(nb):
            d2 = (lo_a + a - centre_a) ** 2 + (lo_b + b - centre_b) ** 2
            dist2[a, b] = d2
            if free[i0 + lo_a + a, j0 + lo_b + b]:
                weight[a, b] = 1.0 / max(np.sqrt(d2), 0.5)
    for k in range(steps):
        r = reach_cells_per_step * k + 0.7072
        r2 = r * r
        a_lo = max(lo_a, int(np.floor(centre_a - r))) - lo_a
        a_hi = min(hi_a, int(np.ceil(centre_a + r))) - lo_a
        b_lo = max(lo_b, int(np.floor(centre_b - r))) - lo_b
        b_hi = min(hi_b, int(np.ceil(centre_b + r))) - lo_b
        total = 0.0
        for a in range(a_lo, a_hi + 1):
            for b in range(b_lo, b_hi + 1):
                if dist2[a, b] <= r2:
                    total += weight[a, b]
        if total == 0.0:
            occupancy[k, fallback_a, fallback_b] += mass
            continue
        scale = mass / total
        outside = 0.0
        for a in range(a_lo, a_hi + 1):
            wa = lo_a + a
            for b in range(b_lo, b_hi + 1):
                if dist2[a, b] <= r2 and weight[a, b] > 0.0:
                    wb = lo_b + b
                    share = scale * weight[a, b]
                    if 0 <= wa < size and 0 <= wb < size:
                        occupancy[k, wa, wb] += np.float32(share)
                    else:
                        outside += share
        leaked[k] += outside


@njit(cache=True, inline="always")
def _splat(out, open_, fa, fb, share, size):
    """Add ``share`` at window point (fa, fb), split bilinearly over open cells; returns the fraction refused.

    ``open_`` is the window's free mask with a ring of blocked cells (index + 1).
    """
    ia = int(np.floor(fa))
    ib = int(np.floor(fb))
    if not (-1 <= ia < size and -1 <= ib < size):
        return np.float32(1.0)
    ta = np.float32(fa - ia)
    tb = np.float32(fb - ib)
    kept = np.float32(0.0)
    for di in range(2):
        for dj in range(2):
            w = (ta if di else 1 - ta) * (tb if dj else 1 - tb)
            if open_[ia + 1 + di, ib + 1 + dj]:
                out[ia + di, ib + dj] += share * w
            else:
                kept += w
    return kept


@njit(cache=True)
def _window_open(free, i0, j0, size):
    """The window's free cells, with a ring of blocked cells so corner look-ups need no bounds."""
    nx = free.shape[0]
    ny = free.shape[1]
    open_ = np.zeros((size + 2, size + 2), dtype=np.bool_)
    for a in range(size):
        gi = i0 + a
        if 0 <= gi < nx:
            for b in range(size):
                gj = j0 + b
                if 0 <= gj < ny:
                    open_[a + 1, b + 1] = free[gi, gj]
    return open_


@njit(cache=True)
def heading_wander(occupancy, free, i0, j0, centre_a, centre_b, sigma_rad_per_sqrt_s, time_step):
    """Rotate each step's grid about the observed point by a random heading error, in place.

    A person's heading drifts away from any model's: at step k the predicted
    distribution is averaged over rotations by ``delta ~ N(0, sigma^2 k dt)``
    about the observed point (window cell-centre coordinates ``centre_a``,
    ``centre_b``), so the error is persistent (it grows with distance walked),
    unlike per-step action noise. Three-point Gauss-Hermite rule in delta: 2/3 of
    each cell's mass stays, 1/6 goes to each of the two rotations by
    ``+-sqrt(3) sigma_k``, split bilinearly; shares that would land on a blocked
    cell, off the arena or off the window stay where they are, and so does the
    mass of cells holding less than ``SPREAD_MIN_MASS``. Mass is conserved.
    """
    steps = occupancy.shape[0]
    size = occupancy.shape[1]
    open_ = _window_open(free, i0, j0, size)
    out = np.empty((size, size), dtype=np.float32)
    third = np.float32(2.0 / 3.0)
    sixth = np.float32(1.0 / 6.0)
    for k in range(1, steps):
        delta = np.sqrt(3.0 * k * time_step) * sigma_rad_per_sqrt_s
        if delta <= 0.0:
            continue
        cos_d = np.cos(delta)
        sin_d = np.sin(delta)
        grid = occupancy[k]
        out[:, :] = grid
        for a in range(size):
            for b in range(size):
                mass = grid[a, b]
                if mass < SPREAD_MIN_MASS:
                    continue
                share = mass * sixth
                out[a, b] -= mass - mass * third
                da = a - centre_a
                db = b - centre_b
                for side in range(2):
                    s = sin_d if side == 0 else -sin_d
                    fa = centre_a + cos_d * da - s * db
                    fb = centre_b + s * da + cos_d * db
                    # Two statements: _splat may add to out[a, b] itself.
                    kept = _splat(out, open_, fa, fb, share, size)
                    out[a, b] += share * kept
        grid[:, :] = out


@njit(cache=True)
def speed_stretch(occupancy, free, i0, j0, centre_a, centre_b, sigma):
    """Stretch each step's grid radially about the observed point by a random speed error, in place.

    The along-track twin of :func:`heading_wander`: a chain walks at its speed mixture
    drawn afresh every step, which averages the speed out, so a person who keeps one
    speed the mixture is unsure of (or a faster one than it holds) is spread too
    little along their path. Each grid (k >= 1) is averaged over ``x -> c + (1 + e)(x - c)``,
    ``e ~ N(0, sigma^2)`` (the same relative error at every step: a persistent
    speed error), three-point Gauss-Hermite: 2/3 of each cell's mass stays, 1/6 goes
    to each of the stretches by ``1 +- sqrt(3) sigma`` (``sigma`` at most 1/sqrt(3)),
    split bilinearly; shares that would land on a blocked cell, off the arena or off
    the window stay where they are, and so does the mass of cells holding less than
    ``SPREAD_MIN_MASS``. Mass is conserved.
    """
    steps = occupancy.shape[0]
    size = occupancy.shape[1]
    f = min(np.sqrt(3.0) * sigma, 1.0)
    if f <= 0.0:
        return
    open_ = _window_open(free, i0, j0, size)
    out = np.empty((size, size), dtype=np.float32)
    third = np.float32(2.0 / 3.0)
    sixth = np.float32(1.0 / 6.0)
    for k in range(1, steps):
        grid = occupancy[k]
        out[:, :] = grid
        for a in range(size):
            for b in range(size):
                mass = grid[a, b]
                if mass < SPREAD_MIN_MASS:
                    continue
                share = mass * sixth
                out[a, b] -= mass - mass * third
                da = a - centre_a
                db = b - centre_b
                for side in range(2):
                    scale = 1.0 + f if side == 0 else 1.0 - f
                    fa = centre_a + scale * da
                    fb = centre_b + scale * db
                    # Two statements: _splat may add to out[a, b] itself.
                    kept = _splat(out, open_, fa, fb, share, size)
                    out[a, b] += share * kept
        grid[:, :] = out
