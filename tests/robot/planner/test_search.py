"""The two search kernels on small hand-checkable graphs: window_dp (phase 1) and wavefront (phase 2)."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from scaffold_agents.robot.planner.lattice import DIRECTIONS, build_lattice, build_static_map
from scaffold_agents.robot.planner.obstacle_map import pack_obstacles
from scaffold_agents.robot.planner.problem import PlannerConfig
from scaffold_agents.robot.planner.search import FOUND, UNREACHABLE, SearchGraph, wavefront, window_dp

NO_OBSTACLES = pack_obstacles([], 0.0).kernel_args()
HALF_WIDTH = np.full(3, 0.1)


# -- phase 1: window_dp ---------------------------------------------------------------------
# Three nodes on a line, A - B - C (1 m apart), two layers of 1 s. Edges, in this order:
A, B, C = 0, 1, 2
EDGES = [(A, A), (A, B), (B, B), (B, C), (C, C)]
AA, AB, BB, BC, CC = range(5)


def _window(risk=None, e_static=None, e_kept=None, p_th=0.1):
    node_pos = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [2.0, 0.0, 1.0]])
    e_src = np.array([s for s, _ in EDGES], dtype=np.int64)
    e_dst = np.array([d for _, d in EDGES], dtype=np.int64)
    n_layers, n_edges = 2, len(EDGES)
    risk = np.zeros((n_layers, n_edges)) if risk is None else risk
    exposure = np.maximum(risk - p_th, 0.0) * 1.0  # dt = 1 s
    e_static = np.ones(n_edges, dtype=np.uint8) if e_static is None else e_static
    e_reach = np.ones((n_layers, n_edges), dtype=np.uint8)
    e_kept = np.zeros((n_layers, n_edges), dtype=np.uint8) if e_kept is None else e_kept
    t_layers = np.array([0.0, 1.0, 2.0])
    return window_dp(node_pos, e_src, e_dst, e_static, e_reach, risk, exposure, p_th, A, t_layers,
                     NO_OBSTACLES, e_kept)


def test_window_dp_reaches_one_edge_per_layer():
    reach, parent, best, best_parent = _window()
    assert reach.tolist() == [[1, 0, 0], [1, 1, 0], [1, 1, 1]]
    assert parent[1, B] == AB and parent[2, C] == BC and parent[2, A] == AA
    assert best.tolist() == [[0.0, np.inf, np.inf], [0.0, 0.0, np.inf], [0.0, 0.0, 0.0]]
    assert best_parent[2, C] == BC


def test_window_dp_risky_edge_is_not_strict_but_is_the_least_exposure_escape():
    risk = np.zeros((2, len(EDGES)))
    risk[0, AB] = 0.5  # above p_th = 0.1 in the first layer only
    reach, parent, best, best_parent = _window(risk)
    assert reach[1].tolist() == [1, 0, 0]  # B is not strictly reachable at t = 1 ...
    assert reach[2].tolist() == [1, 1, 0]  # ... only a layer later, and C not at all
    assert parent[2, B] == AB
    assert best[1, B] == pytest.approx(0.4)  # (0.5 - 0.1) * 1 s
    assert best[2, B] == 0.0  # waiting first costs nothing
    assert best[2, C] == pytest.approx(0.4) and best_parent[2, C] == BC


def test_window_dp_skips_statically_blocked_edges():
    e_static = np.ones(len(EDGES), dtype=np.uint8)
    e_static[AB] = 0
    reach, _, best, _ = _window(e_static=e_static)
    assert reach[2].tolist() == [1, 0, 0]
    assert np.isinf(best[2, B]) and np.isinf(best[2, C])


def test_window_dp_tries_the_previous_plans_edges_first():
    # Two edges into B in layer 1 (A -> B and B -> B): without a kept edge the first listed wins,
    # with B -> B kept (the previous plan waited at B), that one is B's strict parent.
    _, parent, _, _ = _window()
    assert parent[2, B] == AB
    kept = np.zeros((2, len(EDGES)), dtype=np.uint8)
    kept[1, BB] = 1
    _, parent, _, _ = _window(e_kept=kept)
    assert parent[2, B] == BB


# -- phase 2: wavefront ---------------------------------------------------------------------
# A 5 x 5 lattice of 1 m cells (nodes at 0.5 .. 4.5 m), one flight level: moves of one cell in
# x, y or both per 1 s layer. On an empty floor the arrival layer is the Chebyshev distance.

def _planar(obstacles=()):
    config = PlannerConfig(arena_min=(0.0, 0.0, 0.0), arena_max=(5.0, 5.0, 2.0), obstacles=obstacles,
                           resolution_m=1.0, flight_height_m=1.0, z_levels=1)
    lattice = build_lattice(config)
    return lattice, build_static_map(lattice, config, HALF_WIDTH)


def _arrival(lattice, static, start: tuple[int, int], goal: tuple[int, int], k_max: int = 30):
    nz, ny, words = lattice.nz, lattice.ny, lattice.words
    R_lat = np.zeros((k_max + 1, nz, ny, words), dtype=np.uint64)
    R_sp = np.zeros((k_max + 1, 1), dtype=np.uint8)
    ix, iy = start
    R_lat[0, 0, iy, ix // 64] |= np.uint64(1) << np.uint64(ix % 64)
    graph = SearchGraph(lattice.nx, lattice.ny, lattice.x0, lattice.y0, lattice.levels, lattice.resolution,
                        static.bits, static.ok, DIRECTIONS, np.zeros((1, 3)), np.zeros(0, dtype=np.int64),
                        np.zeros(0, dtype=np.int64), lattice.node_id(goal[0], goal[1], 0))
    status, k = wavefront(graph, NO_OBSTACLES, -1e9, 1.0, 0.0, 0, k_max, R_lat, R_sp,
                          np.zeros((nz, ny, words), dtype=np.uint64), np.zeros(1, dtype=np.uint8))
    return status, k


def _bfs(static, start: tuple[int, int], goal: tuple[int, int]) -> int | None:
    """Plain breadth-first search over the same static move table (the reference)."""
    dist = {start: 0}
    queue = deque([start])
    while queue:
        ix, iy = queue.popleft()
        for d, (dx, dy, dz) in enumerate(DIRECTIONS):
            if dz == 0 and static.ok[0, iy, ix, d] and (ix + dx, iy + dy) not in dist:
                dist[(ix + dx, iy + dy)] = dist[(ix, iy)] + 1
                queue.append((ix + dx, iy + dy))
    return dist.get(goal)


def test_wavefront_on_an_empty_floor_arrives_after_the_chebyshev_distance():
    lattice, static = _planar()
    for goal in [(0, 0), (1, 0), (4, 0), (4, 4), (2, 4), (3, 1)]:
        status, k = _arrival(lattice, static, (0, 0), goal)
        assert status == FOUND
        assert k == max(goal), goal


def test_wavefront_a_wall_forces_a_detour():
    # A wall at x in [2, 3] from y = 0 to y = 3 (cells iy 0..2 of column 2), the full height.
    # From (0, 0) to (4, 0): around its end, (1,1) (1,2) (1,3) (2,3) (3,3) (4,2) (4,1) (4,0) —
    # 8 moves, not 4; the diagonals past the wall's corners would graze it (half-width 0.1 m).
    lattice, static = _planar(obstacles=(((2.0, 0.0, 0.0), (3.0, 3.0, 2.0)),))
    status, k = _arrival(lattice, static, (0, 0), (4, 0))
    assert (status, k) == (FOUND, 8)
    assert k == _bfs(static, (0, 0), (4, 0))
    # Along the wall's open side nothing changes.
    assert _arrival(lattice, static, (0, 4), (4, 4)) == (FOUND, 4)


def test_wavefront_a_closed_wall_is_unreachable_not_a_timeout():
    lattice, static = _planar(obstacles=(((2.0, 0.0, 0.0), (3.0, 5.0, 2.0)),))
    status, _ = _arrival(lattice, static, (0, 0), (4, 0))
    assert status == UNREACHABLE
    assert _bfs(static, (0, 0), (4, 0)) is None
