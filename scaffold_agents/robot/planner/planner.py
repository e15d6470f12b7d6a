"""One planning cycle, end to end: splice, obstacle map, human window, search, output.

    planner = TrajectoryPlanner(config)   # a PlannerConfig; robot/block_settings.py makes one from a fleet file
    result = planner.plan(PlanRequest(t_now, position, goal, v_p, teb, radius, priority,
                                      peers=..., risk=..., previous=last_plan))
    fly(result.plan)          # always flyable, also when result.status == "failed"

What a cycle does (see the modules for the math), one ``TrajectoryPlanner`` method
per stage, called in this order by ``_plan``:

1. ``_splice_and_map``: :func:`.commitment.splice` keeps the previous plan's
   committed part; the search starts where it ends, on the previous plan's grid
   rhythm. ``_check_goal_and_start`` refuses a goal or a start inside a box.
2. ``_obstacle_map``: static boxes grown by TEB + radius (cached per TEB),
   every peer as moving boxes (:mod:`.peer_model`), packed for the kernels.
3. ``_special_nodes``: nodes off the lattice: the start, the take-off column,
   the landing column down to the pad, so a plan covers the whole flight.
   ``_layer_times``: the first layer on the previous plan's rhythm, then one
   per lattice step; the layers starting inside the human window are phase 1's.
4. Phase 1, the human window (:mod:`.human_window`, :func:`.search.window_dp`):
   ``_window_graph``, then ``_human_tables``: risk sampled densely on every
   usable edge, one predictor call.
5. Phase 2, the bit-parallel wavefront (:func:`.search.wavefront`) to the
   first layer where the goal is reached and holding it is free forever,
   then the parent walk back (``_wavefront``, ``_assemble``). ``_search`` runs
   ``_strict_search`` (every constraint), else ``_yield_search`` (the priority
   order gives way), else ``_escape_search`` (human risk gives way).
6. ``_output``: absolute times, straight runs merged, the hover tail implied.

If no path keeps human risk <= P_th inside the window (a human walked onto the
robot), the least-exposure escape is returned instead of nothing (every person
either walking on as predicted or standing where they are now); if no
deterministic path exists at all, the result is "failed" with a reason and
the rule-5 hold. ``plan`` never raises on a bad scene.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Callable, Sequence

import numpy as np
from numba import njit

from scaffold_agents.robot.planner import commitment
from scaffold_agents.robot.planner.geometry import segment_hits_static
from scaffold_agents.robot.planner.human_window import RiskTables, segment_samples, window_risk_tables
from scaffold_agents.robot.planner.lattice import DIRECTIONS, Lattice, StaticMap, build_lattice, build_static_map
from scaffold_agents.robot.planner.obstacle_map import MovingObstacles, pack_obstacles
from scaffold_agents.robot.planner.outcome import PlanOutcome
from scaffold_agents.robot.planner.peer_model import peer_obstacles
from scaffold_agents.robot.planner.problem import Plan, PlannerConfig, PlanRequest, PlanResult, PlanStats, Status
from scaffold_agents.robot.planner.search import (
    FOUND,
    UNREACHABLE,
    SearchGraph,
    backtrack,
    hover_free,
    hover_free_until,
    wavefront,
    window_dp,
)
from scaffold_agents.robot.planner.trajectory import Trajectory

_TOL = 1e-9
# How long a hold past the window must be clear of the peers' plans, tried in order (s).
HOLD_FREE_S = np.array([np.inf, 30.0, 15.0, 8.0, 4.0])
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
def _hovers_free(points, t_from, ob):
    """(N,) uint8: 1 where holding the point from t_from on never meets an obstacle."""
    scratch = np.zeros((4, 3))
    out = np.zeros(points.shape[0], dtype=np.uint8)
    for i in range(points.shape[0]):
        if hover_free(points[i], t_from, ob, scratch):
            out[i] = 1
    return out


@njit(cache=True)
def _longest_free_hover(points, t_from, horizons_s, ob):
    """(index, horizon): the first point whose hover from t_from is free for the longest of the horizons.

    Horizons are tried longest first; (-1, -1) if no point is free even for the shortest.
    """
    scratch = np.zeros((4, 3))
    for h in range(horizons_s.shape[0]):
        for i in range(points.shape[0]):
            if hover_free_until(points[i], t_from, t_from + horizons_s[h], ob, scratch):
                return i, h
    return -1, -1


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


# -- what the stages pass on ----------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Start:
    """Stage 1: the cycle's clock and speed, where the search starts, and the static map it uses."""

    t_now: float
    v_p: float  # per-axis speed bound
    dt: float  # one lattice step at v_p
    sp: commitment.Splice
    own_h: np.ndarray  # own box half-widths: TEB + body radius
    static: StaticMap  # arena and boxes grown by own_h + the clearance
    goal: np.ndarray


@dataclass(frozen=True, eq=False)
class _ObstacleMap:
    """Stage 2: every peer as moving boxes, and their hard part alone (no priority tubes)."""

    obstacles: MovingObstacles
    hard: MovingObstacles  # possible positions and gone peers; ``obstacles`` itself when there are no tubes

    @property
    def has_tubes(self) -> bool:
        """Whether there is a priority order to give way (higher-priority plans' tubes)."""
        return self.hard is not self.obstacles


@dataclass(frozen=True, eq=False)
class _Special:
    """Stage 3: the nodes off the lattice, and the pads where the floor is no obstacle."""

    nodes: _Nodes
    start_id: int
    goal_id: int
    pads: tuple[np.ndarray, ...]  # (2,) each: the start, the take-off base, the goal
    positions: np.ndarray  # (M, 3): special node j is id lattice.size + j


@dataclass(frozen=True, eq=False)
class _Layers:
    """Layer times relative to t_now: layer 0 at the search start, k1 window layers, phase 2 up to k_max."""

    first: float  # the first layer's duration (<= dt: the previous plan's rhythm)
    window_end: float  # human risk is a hard constraint up to here
    k1: int
    k_max: int
    t_layers: np.ndarray  # (k1 + 1,)
    tg0: float  # phase 2's layer k is at tg0 + k dt


@dataclass(frozen=True, eq=False)
class _WindowGraph:
    """Phase 1's layered graph around the start: the window's nodes and edges."""

    ids: np.ndarray  # (V,) node ids
    pos: np.ndarray  # (V, 3)
    e_src: np.ndarray  # (E,) waits first
    e_dst: np.ndarray
    e_reach: np.ndarray  # (k1, E) short enough for layer k's duration
    e_static: np.ndarray  # (E,) statically free
    source_layer: np.ndarray  # (V,) the first layer a node can be reached at all
    start_v: int


@dataclass(frozen=True, eq=False)
class _Held:
    """Humans held at one instant's predicted distribution: the nodes that distribution makes unsafe."""

    lat_block: np.ndarray  # (nz, ny, words) lattice bits phase 2 may not hold
    sp_block: np.ndarray  # (max(1, M),) the same for the special nodes
    unsafe: np.ndarray  # (V,) bool per window node

    def any(self) -> bool:
        """Whether phase 2 has any node blocked."""
        return bool(self.lat_block.any() or self.sp_block.any())

    def released(self) -> _Held:
        """Nothing blocked in phase 2 (the humans assumed to move on); ``unsafe`` kept."""
        return _Held(np.zeros_like(self.lat_block), np.zeros_like(self.sp_block), self.unsafe)


@dataclass(frozen=True, eq=False)
class _HumanTables:
    """Stage 4's predictor call: risk per window edge and layer, the humans held past the window."""

    tables: RiskTables
    held: _Held  # at the window's end, grown by the hold margin
    committed_max_risk: float  # of the kept committed prefix, for the stats


@dataclass(frozen=True, eq=False)
class _Search:
    """Everything the searches read, fixed once the human tables exist."""

    request: PlanRequest
    start: _Start
    moving: _ObstacleMap
    special: _Special
    layers: _Layers
    graph: _WindowGraph
    humans: _HumanTables
    e_kept: np.ndarray  # (k1, E) window edges continuing the previous plan
    phase2: SearchGraph  # the lattice, its static moves, the special nodes and edges


@dataclass(frozen=True, eq=False)
class _WindowLabels:
    """window_dp's answer: the strict frontier at layer k1, and every node's least exposure."""

    frontier: np.ndarray  # window nodes reached at layer k1 with risk <= P_th all the way
    parent: np.ndarray  # (k1 + 1, V) strict parent edges
    best: np.ndarray  # (k1 + 1, V) least exposure (inf: unreachable)
    best_parent: np.ndarray


@dataclass(frozen=True, eq=False)
class _Wave:
    """Phase 2's answer: the status, the layer it ended at, and the reach bitsets backtrack walks."""

    status: int
    K: int
    R_lat: np.ndarray
    R_sp: np.ndarray


@dataclass(frozen=True, eq=False)
class _Found:
    """A path: window nodes for layers 0..k1, then phase 2's positions (none when holding in the window)."""

    path_win: np.ndarray
    tail: np.ndarray
    reaches_goal: bool
    hold_free_s: float = np.inf  # a hold's end: how long no peer's plan is known to cross it


@dataclass(frozen=True, eq=False)
class _Outcome:
    """The search's answer: what it found and what it gave up for it, or why it found nothing."""

    mode: Status
    kind: PlanOutcome  # with found None: why the result failed
    detail: str = ""
    relaxed: tuple[str, ...] = ()
    found: _Found | None = None


class _Refused(Exception):
    """Ends the cycle early in the plain rule-5 hold, with the failed result's outcome and detail."""

    def __init__(self, kind: PlanOutcome, detail: str = "") -> None:
        super().__init__(kind.value, detail)
        self.kind = kind
        self.detail = detail


def _ending(found: _Found) -> str:
    """How an escape or a yield ends, for its detail."""
    if found.reaches_goal:
        return "then the goal"
    if np.isinf(found.hold_free_s):
        return "holding there"
    return f"holding there (clear of peers' plans for {found.hold_free_s:g} s)"


def _risk_error(exc: Exception) -> _Refused:
    """A predictor that raises fails the cycle (rule-5 hold); plan() itself never raises."""
    return _Refused(PlanOutcome.RISK_ERROR, f"{type(exc).__name__}: {exc}")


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
            return self._failed(request, None, PlanOutcome.BAD_REQUEST, problem, started)
        try:
            return self._plan(request, started)
        except Exception as exc:  # a bad scene must never take the robot down
            return self._failed(request, None, PlanOutcome.INTERNAL_ERROR, f"{type(exc).__name__}: {exc}", started)

    def _plan(self, request: PlanRequest, started: float) -> PlanResult:
        """The stages of the module docstring in order; a refusal on the way ends in the plain rule-5 hold."""
        start = self._splice_and_map(request)
        try:
            self._check_goal_and_start(start)
            moving = self._obstacle_map(request, start)
            special = self._special_nodes(start)
            layers = self._layer_times(request, start)
            graph = self._window_graph(start, special, layers)
            extra = self._prefix_samples(request, start, layers)
            map_done = time.perf_counter()
            humans = self._human_tables(request, start, special, layers, graph, extra)
            risk_done = time.perf_counter()
            e_kept = self._kept_edges(request, start, layers, graph)
            phase2 = self._phase2_graph(start, special)
            search = _Search(request, start, moving, special, layers, graph, humans, e_kept, phase2)
            outcome = self._search(search)
        except _Refused as refused:
            return self._failed(request, start.sp, refused.kind, refused.detail, started)
        search_done = time.perf_counter()
        if outcome.found is None:
            return self._failed(request, start.sp, outcome.kind, outcome.detail, started, moving.hard, map_done,
                                risk_done, search_done, humans.committed_max_risk)
        return self._output(search, outcome, started, map_done, risk_done, search_done)

    # -- 1-3: splice, obstacle map, special nodes, layer times ----------------------------------

    def _splice_and_map(self, request: PlanRequest) -> _Start:
        """Stage 1: keep the previous plan's committed part; pick the static map grown for this robot."""
        v_p = float(request.speed_mps)
        dt = self.lattice.resolution / v_p
        t_now = float(request.t_now)
        sp = commitment.splice(request.previous, t_now, request.position, dt)
        own_h = request.half_width
        static = self.static_map(own_h + self.config.clearance_m)
        return _Start(t_now, v_p, dt, sp, own_h, static, request.goal.astype(np.float64))

    def _check_goal_and_start(self, start: _Start) -> None:
        """Static sanity: no path can end in a box or outside the arena, nor start in a box."""
        goal, h_static = start.goal, start.static.half_width
        if not self._point_free(goal, h_static, exempt=True):
            inside = np.all(goal[:2] - h_static[:2] >= self._arena_lo[:2] - _TOL) and np.all(
                goal[:2] + h_static[:2] <= self._arena_hi[:2] + _TOL
            )
            raise _Refused(PlanOutcome.GOAL_IN_STATIC_OBSTACLE if inside else PlanOutcome.GOAL_OUTSIDE_ARENA)
        if not self._point_free(start.sp.p0, h_static, exempt=True):
            raise _Refused(PlanOutcome.START_IN_STATIC_OBSTACLE)

    def _obstacle_map(self, request: PlanRequest, start: _Start) -> _ObstacleMap:
        """Stage 2: every peer as moving boxes (peer_model); the hard part apart, for yields and holds."""
        cfg, t_now = self.config, start.t_now
        commit_end = t_now + cfg.commit_horizon_s
        horizon_end = start.sp.t0 + cfg.max_plan_duration_s + 2 * start.dt
        boxes = []
        for peer in request.peers:
            try:
                boxes.extend(peer_obstacles(peer, request.priority, start.own_h, cfg, t_now, commit_end, horizon_end))
            except ValueError as exc:
                raise _Refused(PlanOutcome.BAD_PEER_PLAN, str(exc)) from exc
        obstacles = pack_obstacles(boxes, t_now)
        # the hard part: every peer's possible positions and the gone peers, without the STP tubes
        hard = obstacles
        if any(b.kind == "tube" for b in boxes):
            hard = pack_obstacles([b for b in boxes if b.kind != "tube"], t_now)
        return _ObstacleMap(obstacles, hard)

    def _special_nodes(self, start: _Start) -> _Special:
        """Stage 3: the start, the take-off column and the landing column, so a plan covers the whole flight."""
        res = self.lattice.resolution
        sp, goal, h_static = start.sp, start.goal, start.static.half_width
        nodes = _Nodes(self.lattice)
        start_id = nodes.add(sp.p0)
        base = sp.p0 if sp.p_first is None else sp.p_first
        nodes.add(base)
        pads = (sp.p0[:2], base[:2], goal[:2])
        level = self._nearest_level(base[2], h_static)
        if abs(level - base[2]) > _SNAP:  # on the pad, or between levels: a vertical column first
            for p in _column(base, level, res)[1:]:
                nodes.add(p)
        goal_level = self._nearest_level(goal[2], h_static)
        for p in _column(np.array([goal[0], goal[1], goal_level]), float(goal[2]), res):
            nodes.add(p)
        goal_id = nodes.add(goal)
        return _Special(nodes, start_id, goal_id, pads, nodes.special_array)

    def _layer_times(self, request: PlanRequest, start: _Start) -> _Layers:
        """The layers' times: the first one on the previous plan's rhythm, every layer starting in the window."""
        cfg, sp, dt, t_now = self.config, start.sp, start.dt, start.t_now
        first = sp.first_step
        if sp.p_first is None:
            first = self._first_step(sp.p0, start.v_p, dt, start.static.half_width)
        t_first = sp.t0 - t_now
        window_end = (request.human_window_end if request.human_window_end is not None
                      else t_now + cfg.human_horizon_s) - t_now
        k_h = 0
        if request.risk is not None:
            # layers whose start lies inside the window (capped: a far window end is a caller's mistake)
            while k_h < 64 and t_first + (first + (k_h - 1) * dt if k_h > 0 else 0.0) < window_end:
                k_h += 1
        k1 = max(1, k_h)
        t_layers = np.concatenate(([t_first], t_first + first + dt * np.arange(k1)))
        k_max = k1 + max(0, int(np.floor((cfg.max_plan_duration_s - (t_layers[k1] - t_first)) / dt)))
        return _Layers(first, window_end, k1, k_max, t_layers, t_layers[1] - dt)

    # -- 4: phase 1, the human window -------------------------------------------------------

    def _window_graph(self, start: _Start, special: _Special, layers: _Layers) -> _WindowGraph:
        """Phase 1's graph: every node reachable within the window, every edge one layer can take."""
        res, sp, v_p = self.lattice.resolution, start.sp, start.v_p
        first, k1 = layers.first, layers.k1
        reach = first * v_p + (k1 - 1) * res
        win_lat = self.lattice.nodes_within(sp.p0, reach)
        win_sp = [self.lattice.size + j for j, q in enumerate(special.nodes.special)
                  if _chebyshev(q, sp.p0) <= reach + _SNAP]
        win_ids = np.concatenate([win_lat, np.asarray(win_sp, dtype=np.int64)])
        if special.start_id not in set(win_ids.tolist()):
            win_ids = np.concatenate([win_ids, [special.start_id]])
        win_pos = special.nodes.positions(win_ids)
        cheb = _chebyshev(win_pos[:, None, :], win_pos[None, :, :])
        e_src, e_dst = np.nonzero(cheb <= res + _SNAP)
        # waits first: the first edge to reach a node is its parent, so a node reached early waits
        # there (the goal inside the window is arrived at as early as possible)
        order = np.argsort(e_src != e_dst, kind="stable")
        e_src, e_dst = e_src[order], e_dst[order]
        e_len = cheb[e_src, e_dst]
        e_reach = np.stack([e_len <= v_p * (first if k == 0 else start.dt) + _SNAP for k in range(k1)]).astype(np.uint8)
        d0 = _chebyshev(win_pos, sp.p0)
        source_layer = np.where(
            d0 <= _SNAP, 0, np.where(d0 <= first * v_p + _SNAP, 1, 1 + np.ceil((d0 - first * v_p - _SNAP) / res))
        ).astype(np.int64)
        e_static = _edges_static_free(
            win_pos[e_src], win_pos[e_dst], self._exempt(win_pos[e_src], win_pos[e_dst], special.pads),
            start.static.half_width, self._arena_lo, self._arena_hi, self._boxes,
        )
        start_v = int(np.nonzero(win_ids == special.start_id)[0][0])
        return _WindowGraph(win_ids, win_pos, e_src, e_dst, e_reach, e_static, source_layer, start_v)

    def _prefix_samples(self, request: PlanRequest, start: _Start, layers: _Layers) -> tuple | None:
        """The kept committed prefix's risk samples, so its risk is reported from the same predictor call."""
        prefix = start.sp.prefix
        if request.risk is None or len(prefix) <= 1:
            return None
        p_rel = prefix.times - start.t_now
        seg, pos, times, slice_s = segment_samples(
            prefix.positions[:-1], prefix.positions[1:], p_rel[:-1], p_rel[1:], self.config.human_check_step_s
        )
        keep = times - slice_s / 2 < layers.window_end
        seg_v = (prefix.positions[1:] - prefix.positions[:-1]) / np.diff(p_rel)[:, None]
        return pos[keep], times[keep], slice_s[keep], seg_v[seg[keep]]

    def _human_tables(self, request: PlanRequest, start: _Start, special: _Special, layers: _Layers,
                      graph: _WindowGraph, extra: tuple | None) -> _HumanTables:
        """Stage 4's one predictor call: risk on every usable window edge, the humans held past the window."""
        cfg = self.config
        try:
            tables, prefix_risk = window_risk_tables(
                request.risk, graph.pos, graph.e_src, graph.e_dst, graph.e_reach, graph.source_layer, layers.t_layers,
                layers.window_end, start.t_now, start.own_h, start.v_p, cfg, extra, request.risk_per_human,
            )
            held = self._frozen_humans(request, special, graph.ids, start.t_now + layers.window_end, start.own_h,
                                       cfg.human_hold_margin_m)
        except Exception as exc:
            raise _risk_error(exc) from exc
        committed_max_risk = float(prefix_risk.max()) if prefix_risk is not None and prefix_risk.size else 0.0
        return _HumanTables(tables, held, committed_max_risk)

    def _kept_edges(self, request: PlanRequest, start: _Start, layers: _Layers, graph: _WindowGraph) -> np.ndarray:
        """Per layer, the window edges that continue the previous plan: window_dp tries them first (no dithering)."""
        e_kept = np.zeros((layers.k1, graph.e_src.shape[0]), dtype=np.uint8)
        if request.previous is not None:
            on_previous = request.previous.trajectory.position_at(start.t_now + layers.t_layers)  # (k1 + 1, 3)
            for k in range(layers.k1):
                e_kept[k] = (np.abs(graph.pos[graph.e_src] - on_previous[k]).max(axis=1) < _SNAP) & (
                    np.abs(graph.pos[graph.e_dst] - on_previous[k + 1]).max(axis=1) < _SNAP
                )
        return e_kept

    def _window(self, s: _Search, obs: MovingObstacles, costs: RiskTables) -> _WindowLabels:
        """Phase 1 (window_dp) against these obstacles and these risk tables."""
        g = s.graph
        reach_strict, parent, best, best_parent = window_dp(
            g.pos, g.e_src, g.e_dst, g.e_static, g.e_reach, costs.risk, costs.exposure, self.config.p_th, g.start_v,
            s.layers.t_layers, obs.kernel_args(), s.e_kept,
        )
        return _WindowLabels(np.nonzero(reach_strict[s.layers.k1])[0], parent, best, best_parent)

    # -- 5: the search, in the constraint hierarchy's order ---------------------------------

    def _search(self, s: _Search) -> _Outcome:
        """Stage 5: every constraint, else give way in order: the priority order first, human risk last.

        The hard rules (arena, boxes, every peer's possible positions on the new piece, gone
        peers) always hold; then human risk <= P_th; then the priority order (higher-priority
        tubes). A robot is never pushed into a human to make room for a higher-priority plan:
        rule 3 already keeps both robots apart (docs/safety.md, rules 3-4).
        """
        strict = self._window(s, s.moving.obstacles, s.humans.tables)
        if strict.frontier.size:
            return self._strict_search(s, strict)
        yielded = self._yield_search(s)
        return yielded if yielded is not None else self._escape_search(s)

    def _strict_search(self, s: _Search, strict: _WindowLabels) -> _Outcome:
        """Every constraint holds in the window; past it the held humans give way step by step (liveness)."""
        cfg = self.config
        held = s.humans.held
        kind = PlanOutcome.REACHED_GOAL
        wave = self._wavefront(s, strict.frontier, held)
        if wave.status != FOUND and cfg.human_hold_margin_m > 0 and held.any():
            # the margin closes the way (a human standing near the goal): hold them tighter
            held = self._frozen_humans(s.request, s.special, s.graph.ids, s.start.t_now + s.layers.window_end,
                                       s.start.own_h, 0.0)
            wave = self._wavefront(s, strict.frontier, held)
        if wave.status != FOUND and held.any():
            # the held human distribution closes the way (someone standing at the goal, or walking
            # past it): plan as if they move on, assuming as little as will do -- those at the goal;
            # then everybody else stands where they are now; then all -- so the rest of the way still
            # goes round everybody else (corridor seed 0: a plan that assumed all away ran straight
            # through people waiting by a corridor's mouth). The window check applies every cycle.
            kind = PlanOutcome.ASSUMING_MOVE_ON
            wave = self._wavefront_sparing(s, strict.frontier)
        if wave.status == FOUND:
            return _Outcome("ok", kind, found=self._assemble(s, strict.parent, wave))
        return _Outcome("ok", PlanOutcome.GOAL_UNREACHABLE if wave.status == UNREACHABLE else PlanOutcome.TIMEOUT)

    def _wavefront_sparing(self, s: _Search, frontier: np.ndarray) -> _Wave:
        """Phase 2 with the people at the goal released and the others held as at the window's end, then
        as where they are now (a stander's tight spot, not the spread of a walk they may start), then
        with everybody released."""
        for t_freeze, if_spared in ((s.start.t_now + s.layers.window_end, True), (s.start.t_now, False)):
            held = self._frozen_sparing(s, t_freeze, if_spared)
            if held is not None:
                wave = self._wavefront(s, frontier, held)
                if wave.status == FOUND:
                    return wave
        return self._wavefront(s, frontier, s.humans.held.released())

    def _yield_search(self, s: _Search) -> _Outcome | None:
        """Human risk <= P_th by crossing higher-priority tubes inside the window (never their commitments)."""
        if not s.moving.has_tubes:
            return None
        hard = s.moving.hard
        labels = self._window(s, hard, s.humans.tables)
        if not labels.frontier.size:
            return None
        frontier = labels.frontier
        to_goal = _chebyshev(s.graph.pos[frontier], s.start.goal)
        found = self._goal_or_hold(s, frontier, labels.parent, hard, frontier[np.argsort(to_goal, kind="stable")],
                                   s.humans.held.unsafe)
        if found is None:
            return None
        detail = ("keeping clear of a higher-priority plan would mean human risk above P_th; "
                  "crosses it inside the prediction window (its commitment is still avoided), ")
        return _Outcome("escape", PlanOutcome.YIELD, detail + _ending(found), ("priority",), found)

    def _escape_search(self, s: _Search) -> _Outcome:
        """No path keeps risk <= P_th: the least exposure, each person walking on as predicted or standing."""
        # The escape runs when the prediction is failing: each person may also stay where
        # they are now (see human_window), for the exposure and for where it ends.
        request, start, cfg, g = s.request, s.start, self.config, s.graph
        try:
            standing, _ = window_risk_tables(
                request.risk, g.pos, g.e_src, g.e_dst, g.e_reach, g.source_layer, s.layers.t_layers,
                s.layers.window_end, start.t_now, start.own_h, start.v_p, cfg, None, request.risk_per_human,
                standing=True,
            )
            now = self._frozen_humans(request, s.special, g.ids, start.t_now, start.own_h, cfg.human_hold_margin_m)
        except Exception as exc:
            raise _risk_error(exc) from exc
        relaxed: tuple[str, ...]
        obs, relaxed = s.moving.obstacles, ("humans",)
        labels = self._window(s, obs, standing)
        frontier = np.nonzero(np.isfinite(labels.best[s.layers.k1]))[0]
        if not frontier.size and s.moving.has_tubes:
            obs, relaxed = s.moving.hard, ("humans", "priority")
            labels = self._window(s, obs, standing)
            frontier = np.nonzero(np.isfinite(labels.best[s.layers.k1]))[0]
        if not frontier.size:
            return _Outcome("escape", PlanOutcome.START_BLOCKED_BY_PEER, relaxed=relaxed)
        # Where the humans are headed (or stand) counts first: an escape that ends in
        # their held distribution is caught again next cycle (a walker is faster than us).
        found = self._least_exposure(s, labels, frontier, obs, s.humans.held.unsafe | now.unsafe)
        if found is None:
            return _Outcome("escape", PlanOutcome.ESCAPE_BLOCKED, relaxed=relaxed)
        detail = "human risk above P_th on every reachable path; least exposure, "
        if np.isfinite(found.hold_free_s) and "priority" not in relaxed:
            # A hold clear of the priority tubes only for a while gives them up after that.
            relaxed = (*relaxed, "priority")
        return _Outcome("escape", PlanOutcome.ESCAPE, detail + _ending(found), relaxed, found)

    def _least_exposure(self, s: _Search, labels: _WindowLabels, frontier: np.ndarray, hold_obs: MovingObstacles,
                        unsafe: np.ndarray) -> _Found | None:
        """The escape's end: least exposure among the ends clear of the held humans (any end if none is)."""
        exposure = labels.best[s.layers.k1, frontier]
        clear = ~unsafe[frontier]
        pool = frontier[clear] if clear.any() else frontier
        pool_exposure = exposure[clear] if clear.any() else exposure
        cutoff = pool_exposure.min() * (1 + 1e-9) + 1e-12
        order = frontier[np.lexsort((exposure, ~clear))]
        return self._goal_or_hold(s, pool[pool_exposure <= cutoff], labels.best_parent, hold_obs, order, unsafe)

    def _goal_or_hold(self, s: _Search, frontier: np.ndarray, parents: np.ndarray, hold_obs: MovingObstacles,
                      order: np.ndarray, unsafe: np.ndarray) -> _Found | None:
        """To the goal from the frontier if possible, else hover at the window node free the longest.

        Free forever first. Where a higher-ranked plan will sweep every node the window
        reaches (a robot beside a corridor another one plans to pass), the node it reaches
        last: a hover in place would lie in the same plans, and the next cycle plans again.
        The hover past the window is never committed unchecked, so this is liveness only.
        """
        wave = self._wavefront(s, frontier, s.humans.held)
        if wave.status == FOUND:
            return self._assemble(s, parents, wave)
        k1 = s.layers.k1
        t_end = s.layers.t_layers[k1]
        candidates = order[np.argsort(unsafe[order], kind="stable")]
        relax_tubes = hold_obs is not s.moving.hard
        if relax_tubes:
            # Only the priority tubes may give way past the window: the hard rules (a gone
            # peer's possible positions) hold for the whole hover.
            hard_free = _hovers_free(s.graph.pos[candidates], t_end, s.moving.hard.kernel_args())
            candidates = candidates[hard_free.astype(bool)]
        horizons = HOLD_FREE_S if relax_tubes else HOLD_FREE_S[:1]
        i, h = _longest_free_hover(s.graph.pos[candidates], t_end, horizons, hold_obs.kernel_args())
        if i < 0:
            return None
        path = self._window_path(int(candidates[i]), parents, s.graph.e_src, k1)
        return _Found(path, np.zeros((0, 3)), False, float(HOLD_FREE_S[h]))

    # -- phase 2: the wavefront and the walk back -------------------------------------------

    def _wavefront(self, s: _Search, frontier: np.ndarray, held: _Held) -> _Wave:
        """Phase 2 from these window nodes at layer k1 to the goal, the held humans' nodes blocked."""
        lattice, layers, special = self.lattice, s.layers, s.special
        k1, k_max = layers.k1, layers.k_max
        nx, ny = lattice.nx, lattice.ny
        R_lat = np.zeros((k_max + 1, lattice.nz, ny, lattice.words), dtype=np.uint64)
        R_sp = np.zeros((k_max + 1, max(1, special.positions.shape[0])), dtype=np.uint8)
        for v in frontier:
            node = int(s.graph.ids[v])
            if node < lattice.size:
                level, rest = divmod(node, nx * ny)
                iy, ix = divmod(rest, nx)
                R_lat[k1, level, iy, ix // 64] |= np.uint64(1) << np.uint64(ix % 64)
            else:
                R_sp[k1, node - lattice.size] = 1
        obstacles = s.moving.obstacles
        status, K = wavefront(s.phase2, obstacles.kernel_args(), obstacles.t_static, s.start.dt, layers.tg0, k1, k_max,
                              R_lat, R_sp, held.lat_block, held.sp_block)
        return _Wave(status, K, R_lat, R_sp)

    def _assemble(self, s: _Search, frontier_parent: np.ndarray, wave: _Wave) -> _Found:
        """The path to the goal: phase 2's parent walk back, then the window path to its first node."""
        layers, special = s.layers, s.special
        ids = backtrack(s.phase2, s.moving.obstacles.kernel_args(), s.start.dt, layers.tg0, layers.k1, wave.K,
                        s.start.sp.p0, wave.R_lat, wave.R_sp, self._previous_at(s, wave.K))
        if ids[0] < 0:
            raise RuntimeError("backtrack found no predecessor (forward and backward checks disagree)")
        v = int(np.nonzero(s.graph.ids == ids[0])[0][0])
        path_win = self._window_path(v, frontier_parent, s.graph.e_src, layers.k1)
        return _Found(path_win, special.nodes.positions(ids), True)

    @staticmethod
    def _previous_at(s: _Search, K: int) -> np.ndarray:
        """The previous plan at phase 2's layers (NaN in the window): backtrack keeps to it when it can."""
        k1 = s.layers.k1
        out = np.full((K + 1, 3), np.nan)
        if s.request.previous is not None and K >= k1:
            layer_times = s.start.t_now + s.layers.tg0 + s.start.dt * np.arange(K + 1)
            out[k1:] = s.request.previous.trajectory.position_at(layer_times[k1:])
        return out

    # -- 6: output ----------------------------------------------------------------------------

    def _output(self, s: _Search, outcome: _Outcome, started: float, map_done: float, risk_done: float,
                search_done: float) -> PlanResult:
        """Stage 6: absolute times, straight runs merged, the hover tail implied; the path's risk and exposure."""
        found, layers, start, tables = outcome.found, s.layers, s.start, s.humans.tables
        assert found is not None  # called for a search that found a path
        k1, dt, t_now = layers.k1, start.dt, start.t_now
        window_positions = s.graph.pos[found.path_win]
        tail = found.tail
        positions = window_positions if tail.shape[0] == 0 else np.concatenate([window_positions, tail[1:]])
        n_layers = positions.shape[0]
        phase2_times = layers.tg0 + dt * np.arange(k1 + 1, n_layers)
        times = np.concatenate([layers.t_layers[: k1 + 1], phase2_times])[:n_layers] + t_now
        while n_layers > 1 and np.array_equal(positions[n_layers - 1], positions[n_layers - 2]):
            n_layers -= 1  # waiting at the end is the hover tail itself
        positions, times = positions[:n_layers], times[:n_layers]
        trajectory = _tidy(start.sp.prefix.then(Trajectory.from_waypoints(times, positions)))
        path = found.path_win
        used = np.array([self._edge_index(path[k], path[k + 1], s.graph.e_src, s.graph.e_dst) for k in range(k1)])
        has_risk = s.request.risk is not None
        path_risk = tables.risk[np.arange(k1), used] if has_risk else np.zeros(k1)
        max_risk = max(float(np.max(path_risk[np.isfinite(path_risk)], initial=0.0)), 0.0)
        exposure_total = float(tables.exposure[np.arange(k1), used].sum()) if has_risk else 0.0
        plan = Plan(
            trajectory,
            made_at=t_now,
            committed_until=commitment.commitment_end(start.sp.promised_until, t_now, self.config.commit_horizon_s),
            node_time=t_now + float(layers.t_layers[1]),
            node_dt=dt,
        )
        stats = self._stats(started, map_done, risk_done, search_done, int(n_layers - 1), tables.queries,
                            s.moving.obstacles.n, s.humans.committed_max_risk)
        return PlanResult(outcome.mode, plan, outcome.kind, found.reaches_goal, max_risk, exposure_total, stats,
                          outcome.relaxed, outcome.detail)

    # -- helpers ----------------------------------------------------------------------------

    def _frozen_humans(self, request: PlanRequest, special: _Special, win_ids: np.ndarray, t_freeze: float,
                       own_h: np.ndarray, margin: float) -> _Held:
        """Past the window, humans are held at their last predicted distribution (liveness, not safety).

        Without this a standing human next to the path makes the plan "wait until the
        window has passed, then go", which every cycle postpones again. A node is blocked
        when the risk in its footprint grown by half a cell (so every segment between two
        free nodes is covered) exceeds P_th at the window's end.
        """
        risk = request.risk
        return self._held(special, win_ids, own_h, margin,
                          None if risk is None else lambda xy, half: risk(xy, np.full(len(xy), t_freeze), half))

    def _frozen_sparing(self, s: _Search, t_freeze: float, if_spared: bool) -> _Held | None:
        """The humans held at ``t_freeze`` as by ``_frozen_humans`` (no margin), but for those whose own
        footprint risk at the goal exceeds P_th then; None without per-human risk, or with
        ``if_spared`` when nobody's does."""
        per_human = s.request.risk_per_human
        if per_human is None:
            return None
        half = s.start.own_h[:2] + self.config.human_radius_m + self.lattice.resolution / 2.0
        there = np.asarray(per_human(s.start.goal[None, :2], np.array([t_freeze]), half), dtype=np.float64)[:, 0]
        spared = ~(np.where(np.isfinite(there), there, 1.0) <= self.config.p_th)
        if if_spared and not spared.any():
            return None

        def others(xy: np.ndarray, half: np.ndarray) -> np.ndarray:
            per = np.asarray(per_human(xy, np.full(len(xy), t_freeze), half), dtype=np.float64)[~spared]
            per = np.clip(np.where(np.isfinite(per), per, 1.0), 0.0, 1.0)
            return 1.0 - np.prod(1.0 - per, axis=0)

        return self._held(s.special, s.graph.ids, s.start.own_h, 0.0, others)

    def _held(self, special: _Special, win_ids: np.ndarray, own_h: np.ndarray, margin: float,
              risk_at: Callable[[np.ndarray, np.ndarray], np.ndarray] | None) -> _Held:
        """The nodes (below the humans' height) where ``risk_at(xy, half)`` exceeds P_th, as phase 2's blocks."""
        cfg, lattice = self.config, self.lattice
        lat_block = np.zeros((lattice.nz, lattice.ny, lattice.words), dtype=np.uint64)
        sp_pos = special.positions
        sp_block = np.zeros(max(1, sp_pos.shape[0]), dtype=np.uint8)
        if risk_at is None:
            return _Held(lat_block, sp_block, np.zeros(len(win_ids), dtype=bool))
        points = np.concatenate([lattice.positions(np.arange(lattice.size)), sp_pos])
        low = points[:, 2] - own_h[2] < cfg.human_height_m
        unsafe = np.zeros(points.shape[0], dtype=bool)
        if low.any():
            half = own_h[:2] + cfg.human_radius_m + lattice.resolution / 2.0 + margin
            values = np.asarray(risk_at(points[low, :2], half), dtype=np.float64)
            unsafe[low] = ~(np.where(np.isfinite(values), values, 1.0) <= cfg.p_th)
        blocked = np.nonzero(unsafe[: lattice.size])[0]
        level, rest = np.divmod(blocked, lattice.nx * lattice.ny)
        iy, ix = np.divmod(rest, lattice.nx)
        np.bitwise_or.at(lat_block, (level, iy, ix // 64), np.left_shift(np.uint64(1), (ix % 64).astype(np.uint64)))
        sp_block[: sp_pos.shape[0]] = unsafe[lattice.size :]
        return _Held(lat_block, sp_block, unsafe[np.asarray(win_ids)])

    def _nearest_level(self, z: float, half_width: np.ndarray) -> float:
        """The flight level nearest z among those whose box clears the floor and the ceiling."""
        levels = self.lattice.levels
        usable = ((levels - half_width[2] >= self._arena_lo[2] - _TOL)
                  & (levels + half_width[2] <= self._arena_hi[2] + _TOL))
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
    def _exempt(p0: np.ndarray, p1: np.ndarray, pads: Sequence[np.ndarray]) -> np.ndarray:
        """Vertical (or no) motion on a pad: the floor is not an obstacle there (take-off, landing)."""
        vertical = np.abs(p0[:, :2] - p1[:, :2]).max(axis=1) < _SNAP
        on_pad = np.zeros(p0.shape[0], dtype=bool)
        for pad in pads:
            on_pad |= np.abs(p0[:, :2] - pad).max(axis=1) < 10 * _SNAP
        return vertical & on_pad

    def into_arena(self, point: np.ndarray, half_width: np.ndarray) -> np.ndarray:
        """``point`` moved in x and y, as little as can be, to where a box of ``half_width`` (plus
        the clearance) fits between the arena's walls; unchanged where it fits already."""
        out = np.array(point, dtype=np.float64)
        # 1 um more: the static maps round their half-widths to 1 nm, and the check is exact.
        h = np.asarray(half_width, dtype=np.float64)[:2] + self.config.clearance_m + 1e-6
        lo, hi = self._arena_lo[:2] + h, self._arena_hi[:2] - h
        out[:2] = np.clip(out[:2], lo, np.maximum(lo, hi))
        return out

    def goal_free(self, goal: np.ndarray, half_width: np.ndarray) -> bool:
        """Whether ``goal`` with a box of ``half_width`` (plus the clearance) could be planned to."""
        return self._point_free(np.asarray(goal, dtype=np.float64), np.asarray(half_width) + self.config.clearance_m,
                                exempt=True)

    def _point_free(self, p: np.ndarray, half_width: np.ndarray, exempt: bool) -> bool:
        return not segment_hits_static(p, p, half_width, self._arena_lo, self._arena_hi, self._boxes, exempt)

    def _phase2_graph(self, start: _Start, special: _Special) -> SearchGraph:
        """Phase 2's graph for the kernels: the lattice and its static moves, the special nodes and their edges."""
        lattice, static = self.lattice, start.static
        e_src, e_dst = self._special_edges(special.nodes, special.positions, special.pads, static.half_width)
        return SearchGraph(lattice.nx, lattice.ny, lattice.x0, lattice.y0, lattice.levels, lattice.resolution,
                           static.bits, static.ok, DIRECTIONS, special.positions, e_src, e_dst, special.goal_id)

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
        free = _edges_static_free(p0, p1, self._exempt(p0, p1, pads), h_static, self._arena_lo, self._arena_hi,
                                  self._boxes)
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

    def _failed(self, request, sp, kind: PlanOutcome, detail: str, started, obstacles: MovingObstacles | None = None,
                map_done=None, risk_done=None, search_done=None, committed_risk=0.0) -> PlanResult:
        """Rule 5: the committed part and a hover at its end, promised for a fresh ``H_c`` (or longer, below).

        The promise is renewed whatever the peers' sets: the hold is what every peer already
        avoids (our possible positions grow from where it hovers), so promising it again only
        shrinks our set. Not renewing it let two holding robots' sets grow over each other until
        neither could plan (docs/safety.md, rule 5).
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
            committed = commitment.commitment_end(sp.promised_until, t_now, self._hold_promise_s(request, sp))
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
        return PlanResult("failed", plan, kind, False, float("nan"), 0.0, stats, detail=detail)

    def _hold_promise_s(self, request: PlanRequest, sp: commitment.Splice) -> float:
        """How long a hold promises: ``H_c``, or ``H_c + D + T_r`` when it lies in a higher-ranked peer's set.

        Two robots holding just inside each other's possible positions (each set grown by
        its plan's age) can neither plan again (scene family, open room seed 0 at 300 ms:
        three robots held for 40 s). The lower-ranked one then promises its hover for as long as
        its plan may take to arrive: the higher one sees a set that does not grow before its
        own promise ends, and can leave. Any promise to hover is sound (docs/safety.md, rule 5).
        """
        cfg = self.config
        try:
            t_now = float(request.t_now)
            commit_end = t_now + cfg.commit_horizon_s
            boxes = [box for peer in request.peers
                     if peer.priority < request.priority and not peer.is_gone(t_now, cfg)
                     for box in peer_obstacles(peer, request.priority, request.half_width, cfg, t_now, commit_end,
                                               commit_end)
                     if box.kind == "commit"]
            if not boxes or _hovers_free(sp.p0[None], sp.t0 - t_now, pack_obstacles(boxes, t_now).kernel_args())[0]:
                return cfg.commit_horizon_s
        except Exception:  # a bad request or peer plan: the plain hold (the cycle failed anyway); never raise
            return cfg.commit_horizon_s
        return cfg.commit_horizon_s + cfg.delay_bound_s + 1.0 / cfg.planning_rate_hz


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
    cfg = config or PlannerConfig(arena_min=(0.0, 0.0, 0.0), arena_max=(6.0, 5.0, 3.0),
                                  obstacles=(((2.5, 2.0, 0.0), (3.0, 3.0, 3.0)),))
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
