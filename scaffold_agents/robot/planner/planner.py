"""One planning cycle, end to end: splice, obstacle map, human window, search, output.

    planner = TrajectoryPlanner(PlannerConfig.from_fleet(fleet))
    result = planner.plan(PlanRequest(t_now, position, goal, v_p, teb, radius, priority,
                                      peers=..., risk=..., previous=last_plan))
    fly(result.plan)          # always flyable, also when result.status == "failed"

What a cycle does (see the modules for the math):

1. :func:`.commitment.splice`: keep the previous plan's committed part; the
   search starts where it ends, on the previous plan's grid rhythm.
2. The obstacle map: static boxes grown by TEB + radius (cached per TEB),
   every peer as moving boxes (:mod:`.peer_model`), packed for the kernels.
3. Special nodes off the lattice: the start, the take-off column, the
   landing column down to the pad, so a plan covers the whole flight.
4. Phase 1, the human window (:mod:`.human_window`, :func:`.search.window_dp`):
   risk sampled densely on every usable edge, one predictor call.
5. Phase 2, the bit-parallel wavefront (:func:`.search.wavefront`) to the
   first layer where the goal is reached and holding it is free forever,
   then the parent walk back.
6. Output: absolute times, straight runs merged, the hover tail implied.

If no path keeps human risk <= P_th inside the window (a human walked onto the
robot), the least-exposure escape is returned instead of nothing (every person
either walking on as predicted or standing where they are now); if no
deterministic path exists at all, the result is "failed" with a reason and
the rule-5 hold. ``plan`` never raises on a bad scene.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np
from numba import njit

from scaffold_agents.robot.planner import commitment
from scaffold_agents.robot.planner.geometry import segment_blocked, obstacle_step_bounds, segment_hits_static
from scaffold_agents.robot.planner.human_window import RiskTables, segment_samples, window_risk_tables
from scaffold_agents.robot.planner.lattice import DIRECTIONS, Lattice, StaticMap, build_lattice, build_static_map
from scaffold_agents.robot.planner.obstacle_map import MovingObstacles, pack_obstacles
from scaffold_agents.robot.planner.peer_model import peer_obstacles
from scaffold_agents.robot.planner.problem import Plan, PlannerConfig, PlanRequest, PlanResult, PlanStats
from scaffold_agents.robot.planner.search import FOUND, UNREACHABLE, backtrack, hover_free, wavefront, window_dp
from scaffold_agents.robot.planner.trajectory import Trajectory

_TOL = 1e-9
# The reason of a plan that reaches the goal only if the people held near its way move on.
ASSUMING_MOVE_ON = "reached goal (assuming the humans near the way move on)"
# Positions closer than this are the same point: absolute Unix times carry ~2e-7 s of rounding,
# so interpolated positions wander by ~1e-7 m.
_SNAP = 1e-6


@njit(cache=True)
def _edges_static_free(p0, p1, exempt, half_width, arena_lo, arena_hi, boxes):
    out = np.zeros(p0.shape[0], dtype=np.uint8)
    for e in range(p0.shape[0]):
        if not segment_hits_static(p0[e], p1[e], half_width, arena_lo, arena_hi, boxes, exempt[e]):
            out[e] = 1
    return out


@njit(cache=True)
def _segment_free(t0, t1, p0, p1, ob_ts, ob_lo, ob_hi, ob_start, ob_count, ob_ta, ob_tb, ob_H):
    n = ob_ta.shape[0]
    active = np.zeros(n, dtype=np.bool_)
    bb = np.zeros((n, 2, 3))
    scratch = np.zeros((4, 3))
    obstacle_step_bounds(t0, t1, ob_ts, ob_lo, ob_hi, ob_start, ob_count, ob_ta, ob_tb, ob_H, active, bb, scratch)
    return not segment_blocked(t0, t1, p0, p1, active, bb, ob_ts, ob_lo, ob_hi, ob_start, ob_count, ob_ta, ob_tb, ob_H, scratch)


@njit(cache=True)
def _hover_free(p, t_from, ob_ts, ob_lo, ob_hi, ob_start, ob_count, ob_ta, ob_tb, ob_H):
    return hover_free(p, t_from, ob_ts, ob_lo, ob_hi, ob_start, ob_count, ob_ta, ob_tb, ob_H, np.zeros((4, 3)))


def _chebyshev(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(a - b).max(axis=-1)


def _column(base: np.ndarray, target_z: float, step: float) -> list[np.ndarray]:
    """base, then vertical steps of ``step`` toward target_z, the last one shorter."""
    out = [base.copy()]
    z = float(base[2])
    sign = 1.0 if target_z > z else -1.0
    while abs(target_z - z) > step + _TOL:
        z += sign * step
        out.append(np.array([base[0], base[1], z]))
    if abs(target_z - z) > _SNAP:
        out.append(np.array([base[0], base[1], target_z]))
    return out


class _Nodes:
    """Lattice ids [0, N) and special nodes N + j, with positions."""

    def __init__(self, lattice: Lattice) -> None:
        self.lattice = lattice
        self.special: list[np.ndarray] = []

    def add(self, p: np.ndarray) -> int:
        node = self.lattice.node_at(p)
        if node >= 0:
            return node
        for j, q in enumerate(self.special):
            if np.abs(q - p).max() < _SNAP:
                return self.lattice.size + j
        self.special.append(np.asarray(p, dtype=np.float64).copy())
        return self.lattice.size + len(self.special) - 1

    def positions(self, ids: np.ndarray) -> np.ndarray:
        ids = np.asarray(ids, dtype=np.int64)
        out = np.empty((ids.shape[0], 3))
        lat = ids < self.lattice.size
        if lat.any():
            out[lat] = self.lattice.positions(ids[lat])
        if (~lat).any():
            out[~lat] = np.asarray(self.special)[ids[~lat] - self.lattice.size]
        return out

    @property
    def special_array(self) -> np.ndarray:
        return np.asarray(self.special, dtype=np.float64).reshape(-1, 3)


class TrajectoryPlanner:
    """Plans for one robot; keeps the lattice and the static maps between cycles."""

    def __init__(self, config: PlannerConfig) -> None:
        self.config = config
        self.lattice = build_lattice(config)
        self._static: dict[tuple, StaticMap] = {}
        self._arena_lo = np.asarray(config.arena_min, dtype=np.float64)
        self._arena_hi = np.asarray(config.arena_max, dtype=np.float64)
        self._boxes = config.obstacle_array

    def static_map(self, half_width: np.ndarray) -> StaticMap:
        key = tuple(np.round(np.asarray(half_width, dtype=np.float64), 9))
        found = self._static.get(key)
        if found is None:
            if len(self._static) >= 8:
                self._static.pop(next(iter(self._static)))
            found = build_static_map(self.lattice, self.config, np.asarray(key))
            self._static[key] = found
        return found

    # -- the cycle ------------------------------------------------------------------------

    def plan(self, request: PlanRequest) -> PlanResult:
        started = time.perf_counter()
        problem = _validate(request, self.config)
        if problem:
            return self._failed(request, None, f"bad_request: {problem}", started)
        try:
            return self._plan(request, started)
        except Exception as exc:  # a bad scene must never take the robot down
            return self._failed(request, None, f"internal_error: {type(exc).__name__}: {exc}", started)

    def _plan(self, request: PlanRequest, started: float) -> PlanResult:
        cfg = self.config
        lattice = self.lattice
        v_p = float(request.speed_mps)
        res = lattice.resolution
        dt = res / v_p
        t_now = float(request.t_now)
        sp = commitment.splice(request.previous, t_now, request.position, dt)
        own_h = request.half_width
        static = self.static_map(own_h + cfg.clearance_m)
        h_static = static.half_width
        goal = request.goal.astype(np.float64)

        # -- static sanity of goal and start
        if not self._point_free(goal, h_static, exempt=True):
            inside = np.all(goal[:2] - h_static[:2] >= self._arena_lo[:2] - _TOL) and np.all(
                goal[:2] + h_static[:2] <= self._arena_hi[:2] + _TOL
            )
            reason = "goal_in_static_obstacle" if inside else "goal_outside_arena"
            return self._failed(request, sp, reason, started)
        if not self._point_free(sp.p0, h_static, exempt=True):
            return self._failed(request, sp, "start_in_static_obstacle", started)

        # -- moving obstacles
        commit_end = t_now + cfg.commit_horizon_s
        horizon_end = sp.t0 + cfg.max_plan_duration_s + 2 * dt
        boxes = []
        for peer in request.peers:
            try:
                boxes.extend(peer_obstacles(peer, request.priority, own_h, cfg, t_now, commit_end, horizon_end))
            except ValueError as exc:
                return self._failed(request, sp, f"bad_peer_plan: {exc}", started)
        obstacles = pack_obstacles(boxes, t_now)
        # the hard part: every peer's possible positions and the gone peers, without the STP tubes
        hard = obstacles
        if any(b.kind == "tube" for b in boxes):
            hard = pack_obstacles([b for b in boxes if b.kind != "tube"], t_now)
        ob = obstacles.kernel_args()

        # -- nodes: start, take-off column, landing column
        nodes = _Nodes(lattice)
        start_id = nodes.add(sp.p0)
        base = sp.p0 if sp.p_first is None else sp.p_first
        nodes.add(base)
        pads = [sp.p0[:2], base[:2], goal[:2]]
        level = self._nearest_level(base[2], h_static)
        if abs(level - base[2]) > _SNAP:  # on the pad, or between levels: a vertical column first
            for p in _column(base, level, res)[1:]:
                nodes.add(p)
        goal_level = self._nearest_level(goal[2], h_static)
        goal_column = _column(np.array([goal[0], goal[1], goal_level]), float(goal[2]), res)
        for p in goal_column:
            nodes.add(p)
        goal_id = nodes.add(goal)
        sp_pos = nodes.special_array

        # -- layer times (relative to t_now)
        first = sp.first_step
        if sp.p_first is None:
            first = self._first_step(sp.p0, v_p, dt, h_static)
        t_first = sp.t0 - t_now
        window_end = (request.human_window_end if request.human_window_end is not None else t_now + cfg.human_horizon_s) - t_now
        k_h = 0
        if request.risk is not None:
            # layers whose start lies inside the window (capped: a far window end is a caller's mistake)
            while k_h < 64 and t_first + (first + (k_h - 1) * dt if k_h > 0 else 0.0) < window_end:
                k_h += 1
        k1 = max(1, k_h)
        t_layers = np.concatenate(([t_first], t_first + first + dt * np.arange(k1)))
        k_max = k1 + max(0, int(np.floor((cfg.max_plan_duration_s - (t_layers[k1] - t_first)) / dt)))

        # -- phase 1 graph around the start
        reach = first * v_p + (k1 - 1) * res
        win_lat = lattice.nodes_within(sp.p0, reach)
        win_sp = [lattice.size + j for j, q in enumerate(nodes.special) if _chebyshev(q, sp.p0) <= reach + _SNAP]
        win_ids = np.concatenate([win_lat, np.asarray(win_sp, dtype=np.int64)])
        if start_id not in set(win_ids.tolist()):
            win_ids = np.concatenate([win_ids, [start_id]])
        win_pos = nodes.positions(win_ids)
        cheb = _chebyshev(win_pos[:, None, :], win_pos[None, :, :])
        e_src, e_dst = np.nonzero(cheb <= res + _SNAP)
        # waits first: the first edge to reach a node is its parent, so a node reached early waits
        # there (the goal inside the window is arrived at as early as possible)
        order = np.argsort(e_src != e_dst, kind="stable")
        e_src, e_dst = e_src[order], e_dst[order]
        e_len = cheb[e_src, e_dst]
        e_reach = np.stack([e_len <= v_p * (first if k == 0 else dt) + _SNAP for k in range(k1)]).astype(np.uint8)
        d0 = _chebyshev(win_pos, sp.p0)
        source_layer = np.where(
            d0 <= _SNAP, 0, np.where(d0 <= first * v_p + _SNAP, 1, 1 + np.ceil((d0 - first * v_p - _SNAP) / res))
        ).astype(np.int64)
        e_static = _edges_static_free(
            win_pos[e_src], win_pos[e_dst], self._exempt(win_pos[e_src], win_pos[e_dst], pads), h_static,
            self._arena_lo, self._arena_hi, self._boxes,
        )
        start_v = int(np.nonzero(win_ids == start_id)[0][0])

        # committed prefix samples, for reporting its risk in the same predictor call
        prefix = sp.prefix
        extra = None
        if request.risk is not None and len(prefix) > 1:
            p_rel = prefix.times - t_now
            seg, pos, times, slice_s = segment_samples(
                prefix.positions[:-1], prefix.positions[1:], p_rel[:-1], p_rel[1:], cfg.human_check_step_s
            )
            keep = times - slice_s / 2 < window_end
            seg_v = (prefix.positions[1:] - prefix.positions[:-1]) / np.diff(p_rel)[:, None]
            extra = (pos[keep], times[keep], slice_s[keep], seg_v[seg[keep]])
        map_done = time.perf_counter()

        def risk_failed(exc: Exception) -> PlanResult:
            """A predictor that raises fails the cycle (rule-5 hold); plan() itself never raises."""
            return self._failed(request, sp, f"risk_error: {type(exc).__name__}: {exc}", started)

        try:
            tables, prefix_risk = window_risk_tables(
                request.risk, win_pos, e_src, e_dst, e_reach, source_layer, t_layers, window_end, t_now,
                own_h, v_p, cfg, extra, request.risk_per_human,
            )
            lat_block, sp_block, frozen_unsafe = self._frozen_humans(
                request, nodes, win_ids, t_now + window_end, own_h, cfg, cfg.human_hold_margin_m
            )
        except Exception as exc:
            return risk_failed(exc)
        risk_done = time.perf_counter()
        committed_max_risk = float(prefix_risk.max()) if prefix_risk is not None and prefix_risk.size else 0.0

        # Constraint hierarchy when not everything can hold: the hard rules (arena, boxes, every
        # peer's possible positions on the new piece, gone peers) always; then human risk <= P_th;
        # then the priority order (higher-priority tubes). A robot is never pushed into a human to
        # make room for a higher-priority plan: rule 3 already keeps both robots apart.

        e_kept = np.zeros((k1, e_src.shape[0]), dtype=np.uint8)
        if request.previous is not None:
            on_previous = request.previous.trajectory.position_at(t_now + t_layers)  # (k1 + 1, 3)
            for k in range(k1):
                e_kept[k] = (np.abs(win_pos[e_src] - on_previous[k]).max(axis=1) < _SNAP) & (
                    np.abs(win_pos[e_dst] - on_previous[k + 1]).max(axis=1) < _SNAP
                )

        def window(obs: MovingObstacles, costs: RiskTables = tables):
            reach_strict, parent, best, best_parent = window_dp(
                win_pos, e_src, e_dst, e_static, e_reach, costs.risk, costs.exposure, cfg.p_th, start_v, t_layers,
                *obs.kernel_args(), e_kept,
            )
            return np.nonzero(reach_strict[k1])[0], parent, best, best_parent

        # -- phase 2
        nx, ny, nz, W = lattice.nx, lattice.ny, lattice.nz, lattice.words
        tg0 = t_layers[1] - dt
        e2_src, e2_dst = self._special_edges(nodes, sp_pos, pads, h_static)

        def run(frontier: np.ndarray):
            R_lat = np.zeros((k_max + 1, nz, ny, W), dtype=np.uint64)
            R_sp = np.zeros((k_max + 1, max(1, sp_pos.shape[0])), dtype=np.uint8)
            for v in frontier:
                node = int(win_ids[v])
                if node < lattice.size:
                    level, rest = divmod(node, nx * ny)
                    iy, ix = divmod(rest, nx)
                    R_lat[k1, level, iy, ix // 64] |= np.uint64(1) << np.uint64(ix % 64)
                else:
                    R_sp[k1, node - lattice.size] = 1
            status, K = wavefront(
                nx, ny, lattice.x0, lattice.y0, lattice.levels, res, dt, tg0, k1, k_max, static.bits, static.ok,
                DIRECTIONS, sp_pos, e2_src, e2_dst, *ob, obstacles.t_static, goal_id, R_lat, R_sp,
                lat_block, sp_block,
            )
            return status, K, R_lat, R_sp

        def previous_at(K: int) -> np.ndarray:
            out = np.full((K + 1, 3), np.nan)
            if request.previous is not None and K >= k1:
                layer_times = t_now + tg0 + dt * np.arange(K + 1)
                out[k1:] = request.previous.trajectory.position_at(layer_times[k1:])
            return out

        def assemble(frontier_parent: np.ndarray, K: int, R_lat, R_sp) -> tuple[np.ndarray, np.ndarray]:
            ids = backtrack(
                nx, ny, lattice.x0, lattice.y0, lattice.levels, res, dt, tg0, k1, K, static.ok, DIRECTIONS,
                sp_pos, e2_src, e2_dst, *ob, goal_id, sp.p0, R_lat, R_sp, previous_at(K),
            )
            if ids[0] < 0:
                raise RuntimeError("backtrack found no predecessor (forward and backward checks disagree)")
            v = int(np.nonzero(win_ids == ids[0])[0][0])
            return self._window_path(v, frontier_parent, e_src, k1), nodes.positions(ids)

        def goal_or_hold(frontier: np.ndarray, parents: np.ndarray, hold_obs: MovingObstacles, order: np.ndarray,
                         unsafe: Callable[[np.ndarray], np.ndarray]):
            """To the goal from the frontier if possible, else hover at the first frontier node free forever."""
            status, K, R_lat, R_sp = run(frontier)
            if status == FOUND:
                return (*assemble(parents, K, R_lat, R_sp), True)
            for v in order[np.argsort(unsafe(order), kind="stable")]:
                if _hover_free(win_pos[v], t_layers[k1], *hold_obs.kernel_args()):
                    return self._window_path(int(v), parents, e_src, k1), np.zeros((0, 3)), False
            return None

        strict_frontier, parent, _, _ = window(obstacles)
        mode, relaxed, search_fail, found = "ok", (), None, None
        reason = "reached goal"
        if strict_frontier.size:
            status, K, R_lat, R_sp = run(strict_frontier)
            if status != FOUND and cfg.human_hold_margin_m > 0 and (lat_block.any() or sp_block.any()):
                # the margin closes the way (a human standing near the goal): hold them tighter
                lat_block[:], sp_block[:], _ = self._frozen_humans(request, nodes, win_ids, t_now + window_end, own_h, cfg, 0.0)
                status, K, R_lat, R_sp = run(strict_frontier)
            if status != FOUND and (lat_block.any() or sp_block.any()):
                # the held human distribution closes the way (someone walking past the goal):
                # plan as if they move on; the window check still applies every cycle
                lat_block[:] = 0
                sp_block[:] = 0
                status, K, R_lat, R_sp = run(strict_frontier)
                reason = ASSUMING_MOVE_ON
            if status == FOUND:
                found = (*assemble(parent, K, R_lat, R_sp), True)
            else:
                search_fail = "goal_unreachable" if status == UNREACHABLE else "timeout"
        else:
            mode = "escape"
            if hard is not obstacles:
                yield_frontier, y_parent, _, _ = window(hard)
                if yield_frontier.size:
                    to_goal = _chebyshev(win_pos[yield_frontier], goal)
                    found = goal_or_hold(yield_frontier, y_parent, hard, yield_frontier[np.argsort(to_goal, kind="stable")],
                                         frozen_unsafe)
                    relaxed = ("priority",)
                    reason = ("yield: keeping clear of a higher-priority plan would mean human risk above P_th; "
                              "crosses it inside the prediction window (its commitment is still avoided), ")
            if found is None:
                # The escape runs when the prediction is failing: each person may also stay where
                # they are now (see human_window), for the exposure and for where it ends.
                try:
                    standing, _ = window_risk_tables(
                        request.risk, win_pos, e_src, e_dst, e_reach, source_layer, t_layers, window_end, t_now,
                        own_h, v_p, cfg, None, request.risk_per_human, standing=True,
                    )
                    _, _, unsafe_now = self._frozen_humans(request, nodes, win_ids, t_now, own_h, cfg,
                                                           cfg.human_hold_margin_m)
                except Exception as exc:
                    return risk_failed(exc)
                _, _, escape_best, escape_parent = window(obstacles, standing)
                det_frontier = np.nonzero(np.isfinite(escape_best[k1]))[0]
                escape_obs = obstacles
                relaxed = ("humans",)
                if not det_frontier.size and hard is not obstacles:
                    _, _, escape_best, escape_parent = window(hard, standing)
                    det_frontier = np.nonzero(np.isfinite(escape_best[k1]))[0]
                    escape_obs, relaxed = hard, ("humans", "priority")
                if det_frontier.size:
                    # Where the humans are headed (or stand) counts first: an escape that ends in
                    # their held distribution is caught again next cycle (a walker is faster than us).
                    def escape_unsafe(v: np.ndarray) -> np.ndarray:
                        return frozen_unsafe(v) | unsafe_now(v)

                    exposure = escape_best[k1, det_frontier]
                    clear = ~escape_unsafe(det_frontier)
                    pool = det_frontier[clear] if clear.any() else det_frontier
                    pool_exposure = exposure[clear] if clear.any() else exposure
                    cutoff = pool_exposure.min() * (1 + 1e-9) + 1e-12
                    order = det_frontier[np.lexsort((exposure, ~clear))]
                    found = goal_or_hold(pool[pool_exposure <= cutoff], escape_parent, escape_obs, order, escape_unsafe)
                    reason = "escape: human risk above P_th on every reachable path; least exposure, "
                    if found is None:
                        search_fail = "escape_blocked"
                else:
                    search_fail = "start_blocked_by_peer"
            if found is not None:
                reason += "then the goal" if found[2] else "holding there"
        search_done = time.perf_counter()
        if search_fail is not None or found is None:
            return self._failed(request, sp, search_fail or "escape_blocked", started, hard, map_done, risk_done,
                                search_done, committed_max_risk)
        path_win, tail, reaches_goal = found

        # -- output
        window_positions = win_pos[path_win]
        positions = window_positions if tail.shape[0] == 0 else np.concatenate([window_positions, tail[1:]])
        n_layers = positions.shape[0]
        times = np.concatenate([t_layers[: k1 + 1], tg0 + dt * np.arange(k1 + 1, n_layers)])[:n_layers] + t_now
        while n_layers > 1 and np.array_equal(positions[n_layers - 1], positions[n_layers - 2]):
            n_layers -= 1  # waiting at the end is the hover tail itself
        positions, times = positions[:n_layers], times[:n_layers]
        trajectory = _tidy(sp.prefix.then(Trajectory.from_waypoints(times, positions)))
        used = np.array([self._edge_index(path_win[k], path_win[k + 1], e_src, e_dst) for k in range(k1)])
        path_risk = tables.risk[np.arange(k1), used] if request.risk is not None else np.zeros(k1)
        max_risk = max(float(np.max(path_risk[np.isfinite(path_risk)], initial=0.0)), 0.0)
        exposure_total = float(tables.exposure[np.arange(k1), used].sum()) if request.risk is not None else 0.0
        plan = Plan(
            trajectory,
            made_at=t_now,
            committed_until=commitment.commitment_end(sp.promised_until, t_now, cfg.commit_horizon_s),
            node_time=t_now + float(t_layers[1]),
            node_dt=dt,
        )
        stats = self._stats(started, map_done, risk_done, search_done, int(n_layers - 1), tables.queries,
                            obstacles.n, committed_max_risk)
        return PlanResult(mode, plan, reason, reaches_goal, max_risk, exposure_total, stats, relaxed)

    # -- helpers ----------------------------------------------------------------------------

    def _frozen_humans(self, request, nodes: "_Nodes", win_ids: np.ndarray, t_freeze: float, own_h: np.ndarray,
                       cfg: PlannerConfig, margin: float):
        """Past the window, humans are held at their last predicted distribution (liveness, not safety).

        Without this a standing human next to the path makes the plan "wait until the
        window has passed, then go", which every cycle postpones again. A node is blocked
        when the risk in its footprint grown by half a cell (so every segment between two
        free nodes is covered) exceeds P_th at the window's end.
        """
        lattice = self.lattice
        lat_block = np.zeros((lattice.nz, lattice.ny, lattice.words), dtype=np.uint64)
        sp_pos = nodes.special_array
        sp_block = np.zeros(max(1, sp_pos.shape[0]), dtype=np.uint8)
        if request.risk is None:
            return lat_block, sp_block, lambda v: np.zeros(len(v), dtype=bool)
        ids = np.arange(lattice.size)
        points = np.concatenate([lattice.positions(ids), sp_pos])
        low = points[:, 2] - own_h[2] < cfg.human_height_m
        unsafe = np.zeros(points.shape[0], dtype=bool)
        if low.any():
            half = own_h[:2] + cfg.human_radius_m + lattice.resolution / 2.0 + margin
            values = np.asarray(request.risk(points[low, :2], np.full(int(low.sum()), t_freeze), half), dtype=np.float64)
            unsafe[low] = ~(np.where(np.isfinite(values), values, 1.0) <= cfg.p_th)
        blocked = np.nonzero(unsafe[: lattice.size])[0]
        level, rest = np.divmod(blocked, lattice.nx * lattice.ny)
        iy, ix = np.divmod(rest, lattice.nx)
        np.bitwise_or.at(lat_block, (level, iy, ix // 64), np.left_shift(np.uint64(1), (ix % 64).astype(np.uint64)))
        sp_block[: sp_pos.shape[0]] = unsafe[lattice.size :]
        return lat_block, sp_block, lambda v: unsafe[np.asarray(win_ids)[np.asarray(v, dtype=np.int64)]]

    def _nearest_level(self, z: float, half_width: np.ndarray) -> float:
        """The flight level nearest z among those whose box clears the floor and the ceiling."""
        levels = self.lattice.levels
        usable = (levels - half_width[2] >= self._arena_lo[2] - _TOL) & (levels + half_width[2] <= self._arena_hi[2] + _TOL)
        candidates = levels[usable] if usable.any() else levels
        return float(candidates[np.argmin(np.abs(candidates - z))])

    def _first_step(self, p0: np.ndarray, v_p: float, dt: float, own_h: np.ndarray) -> float:
        """Without the previous plan's rhythm: just long enough to reach every surrounding node.

        A robot holding off the lattice (after a hold or mid-escape) would
        otherwise spend a whole step creeping to a node a fraction of a cell away.
        """
        lattice = self.lattice
        if abs(self._nearest_level(p0[2], own_h) - p0[2]) > _SNAP:
            return dt  # the take-off column steps one resolution per layer
        far = 0.0
        for offset, origin in ((p0[0], lattice.x0), (p0[1], lattice.y0)):
            f = (offset - origin) / lattice.resolution
            f -= np.floor(f)
            tiny = _SNAP / lattice.resolution
            far = max(far, 1.0 if (f < tiny or f > 1 - tiny) else max(f, 1.0 - f))
        return far * lattice.resolution / v_p

    @staticmethod
    def _window_path(v: int, parents: np.ndarray, e_src: np.ndarray, k1: int) -> np.ndarray:
        path = np.empty(k1 + 1, dtype=np.int64)
        path[k1] = v
        for k in range(k1, 0, -1):
            e = int(parents[k, v])
            v = int(e_src[e])
            path[k - 1] = v
        return path

    @staticmethod
    def _edge_index(a: int, b: int, e_src: np.ndarray, e_dst: np.ndarray) -> int:
        return int(np.nonzero((e_src == a) & (e_dst == b))[0][0])

    @staticmethod
    def _exempt(p0: np.ndarray, p1: np.ndarray, pads: list[np.ndarray]) -> np.ndarray:
        """Vertical (or no) motion on a pad: the floor is not an obstacle there (take-off, landing)."""
        vertical = np.abs(p0[:, :2] - p1[:, :2]).max(axis=1) < _SNAP
        on_pad = np.zeros(p0.shape[0], dtype=bool)
        for pad in pads:
            on_pad |= np.abs(p0[:, :2] - pad).max(axis=1) < 10 * _SNAP
        return vertical & on_pad

    def goal_free(self, goal: np.ndarray, half_width: np.ndarray) -> bool:
        """Whether ``goal`` with a box of ``half_width`` (plus the clearance) could be planned to."""
        return self._point_free(np.asarray(goal, dtype=np.float64), np.asarray(half_width) + self.config.clearance_m,
                                exempt=True)

    def _point_free(self, p: np.ndarray, half_width: np.ndarray, exempt: bool) -> bool:
        return not segment_hits_static(p, p, half_width, self._arena_lo, self._arena_hi, self._boxes, exempt)

    def _special_edges(self, nodes: _Nodes, sp_pos: np.ndarray, pads, h_static) -> tuple[np.ndarray, np.ndarray]:
        """Phase-2 edges touching a special node (both directions), statically free."""
        lattice = self.lattice
        res = lattice.resolution
        src, dst = [], []
        for j, q in enumerate(sp_pos):
            me = lattice.size + j
            near = lattice.nodes_within(q, res)
            for n in near:
                src += [me, int(n)]
                dst += [int(n), me]
            for i, r in enumerate(sp_pos):
                if np.abs(r - q).max() <= res + _SNAP:
                    src.append(me)
                    dst.append(lattice.size + i)
        if not src:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        src_a = np.asarray(src, dtype=np.int64)
        dst_a = np.asarray(dst, dtype=np.int64)
        p0 = nodes.positions(src_a)
        p1 = nodes.positions(dst_a)
        free = _edges_static_free(p0, p1, self._exempt(p0, p1, pads), h_static, self._arena_lo, self._arena_hi, self._boxes)
        keep = free.astype(bool)
        return src_a[keep], dst_a[keep]

    @staticmethod
    def _stats(started, map_done, risk_done, search_done, steps, queries, n_obstacles, committed_risk) -> PlanStats:
        now = time.perf_counter()
        return PlanStats(
            total_ms=(now - started) * 1e3,
            map_ms=(map_done - started) * 1e3,
            risk_ms=(risk_done - map_done) * 1e3,
            search_ms=(search_done - risk_done) * 1e3,
            steps=steps,
            risk_queries=queries,
            obstacles=n_obstacles,
            committed_max_risk=committed_risk,
        )

    def _failed(self, request, sp, reason, started, obstacles: MovingObstacles | None = None,
                map_done=None, risk_done=None, search_done=None, committed_risk=0.0) -> PlanResult:
        """Rule 5: the committed part and a hover at its end; the hold extends the promise only if it is free.

        ``obstacles``: the hard ones (possible positions, gone peers). A hold is a promise to
        stay put; it must not enter what any peer could commit to, but it may sit under a
        higher-priority plan's remainder (that robot's own rule-3 check keeps it off us).
        """
        t_now = float(request.t_now) if np.isfinite(request.t_now) else 0.0
        if sp is None:
            try:
                res = self.lattice.resolution
                speed = float(request.speed_mps) if np.isfinite(request.speed_mps) and request.speed_mps > 0 else 1.0
                sp = commitment.splice(request.previous, t_now, request.position, res / speed)
            except Exception:
                sp = None
        plan = None
        if sp is not None and np.isfinite(sp.p0).all():
            committed = sp.promised_until
            if obstacles is not None:
                commit_end = t_now + self.config.commit_horizon_s
                if commit_end > sp.t0 and _segment_free(sp.t0 - t_now, commit_end - t_now, sp.p0, sp.p0,
                                                        *obstacles.kernel_args()):
                    committed = commit_end
            plan = Plan(_tidy(commitment.hold_trajectory(sp)), made_at=t_now, committed_until=committed)
        now = time.perf_counter()
        stats = PlanStats(
            total_ms=(now - started) * 1e3,
            map_ms=((map_done or now) - started) * 1e3,
            risk_ms=((risk_done or now) - (map_done or now)) * 1e3,
            search_ms=((search_done or now) - (risk_done or now)) * 1e3,
            obstacles=obstacles.n if obstacles is not None else 0,
            committed_max_risk=committed_risk,
        )
        return PlanResult("failed", plan, reason, False, float("nan"), 0.0, stats)


def _tidy(trajectory: Trajectory) -> Trajectory:
    """Straight runs merged and a trailing hover dropped: the same motion in fewer samples."""
    trajectory = trajectory.simplified()
    n = len(trajectory)
    while n > 1 and np.array_equal(trajectory.positions[n - 1], trajectory.positions[n - 2]):
        n -= 1
    if n == len(trajectory):
        return trajectory
    return Trajectory.from_waypoints(trajectory.times[:n], trajectory.positions[:n])


def _validate(request: PlanRequest, config: PlannerConfig) -> str:
    """Why the request cannot be planned, or ''."""
    checks = [
        (np.isfinite(request.t_now), "t_now is not finite"),
        (request.position.shape == (3,) and np.isfinite(request.position).all(), "position must be 3 finite numbers"),
        (request.goal.shape == (3,) and np.isfinite(request.goal).all(), "goal must be 3 finite numbers"),
        (np.isfinite(request.speed_mps) and request.speed_mps > 0, "speed_mps must be positive"),
        (request.teb_m.shape == (3,) and np.isfinite(request.teb_m).all() and (request.teb_m >= 0).all(),
         "teb_m must be 3 finite non-negative numbers"),
        (np.isfinite(request.body_radius_m) and request.body_radius_m >= 0, "body_radius_m must be >= 0"),
    ]
    for ok, message in checks:
        if not ok:
            return message
    return ""


def warm_up(config: PlannerConfig | None = None) -> float:
    """Compile (or load from numba's cache) every kernel with one small plan; returns seconds taken."""
    from scaffold_agents.robot.planner.problem import PeerPlan

    started = time.perf_counter()
    cfg = config or PlannerConfig(arena_min=(0.0, 0.0, 0.0), arena_max=(6.0, 5.0, 3.0), obstacles=(((2.5, 2.0, 0.0), (3.0, 3.0, 3.0)),))
    planner = TrajectoryPlanner(cfg)
    peer_traj = Trajectory.from_waypoints(np.array([0.0, 10.0]), np.array([[5.0, 1.0, 1.0], [1.0, 4.0, 1.0]]))
    peer = PeerPlan("warm", 0, peer_traj, np.full(3, 0.2), 0.1, 0.5, 0.0, 0.6)

    def risk(xy, t, hw):
        return np.zeros(np.asarray(xy).shape[0])

    def crowd(xy, t, hw):  # a human standing on the robot: the escape path
        return np.where(np.abs(np.asarray(xy) - [1.0, 1.0]).max(axis=1) < 1.0, 0.5, 0.0)

    request = PlanRequest(0.0, np.array([1.0, 1.0, 0.0]), np.array([5.0, 4.0, 0.0]), 0.5, np.full(3, 0.2), 0.1, 1,
                          peers=(peer,), risk=risk)
    result = planner.plan(request)
    planner.plan(replace(request, t_now=0.1, previous=result.plan))
    planner.plan(replace(request, position=np.array([1.0, 1.0, 1.0]), risk=crowd))
    planner.plan(replace(request, goal=np.array([2.75, 2.5, 1.0])))  # inside the box: fails
    planner.plan(replace(request, peers=(replace(peer, alive=False),)))
    return time.perf_counter() - started
