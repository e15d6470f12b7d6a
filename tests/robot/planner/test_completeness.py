"""Small grids where brute force can tell: the planner finds a plan whenever one exists.

On a 4 x 3 lattice (1 m cells, dt = 2 s) with random crossing peers and
walls, every sequence of king's moves and waits of up to L steps is
enumerated, each step judged by the independent dense-time checker (with a
hair more clearance than the planner keeps, so anything it accepts the exact
planner must accept too), and the path must end on the goal with the hover
there free forever. Whenever such a path exists, the planner must return a
plan arriving no later; whatever it returns must pass the checker.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from hypothesis import event, given, settings
from hypothesis import strategies as st

from scaffold_agents.robot.planner.checker import check_plan, check_samples
from scaffold_agents.robot.planner.planner import TrajectoryPlanner
from scaffold_agents.robot.planner.trajectory import Trajectory
from tests.robot.planner import scenes as S

TEB = np.full(3, 0.1)
RADIUS = 0.05
SPEED = 0.5
CFG = S.config((4.0, 3.0, 2.0), resolution_m=1.0, flight_height_m=1.0)
PLANNER = TrajectoryPlanner(CFG)
DT = CFG.resolution_m / SPEED
NX, NY = 4, 3
NODES = [(0.5 + i, 0.5 + j, 1.0) for j in range(NY) for i in range(NX)]
STEPS = 6


def neighbours(n: int) -> list[int]:
    x, y = n % NX, n // NX
    return [(y + dy) * NX + x + dx for dy in (-1, 0, 1) for dx in (-1, 0, 1) if 0 <= x + dx < NX and 0 <= y + dy < NY]


def brute_force(req, cfg) -> int | None:
    """Smallest number of steps of any checker-approved path start -> goal (then hovering), or None."""
    t = req.t_now
    commit = t + cfg.commit_horizon_s
    horizon = max([t + STEPS * DT] + [p.trajectory.end_time for p in req.peers]) + 2.0
    clearance = cfg.clearance_m + 1e-3

    @lru_cache(maxsize=None)
    def edge_ok(a: int, b: int, k: int) -> bool:
        t0, t1 = t + k * DT, t + (k + 1) * DT
        trajectory = Trajectory.from_waypoints(np.array([t0, t1]), np.array([NODES[a], NODES[b]]))
        return not check_samples(req, trajectory, commit, cfg, t0, t1, t, clearance_m=clearance, sample_dt=0.005)

    @lru_cache(maxsize=None)
    def hover_ok(g: int, k: int) -> bool:
        t0 = t + k * DT
        trajectory = Trajectory.hover(t0, np.array(NODES[g]))
        return not check_samples(req, trajectory, commit, cfg, t0, horizon, t, clearance_m=clearance, sample_dt=0.005)

    start, goal = NODES.index(tuple(req.position)), NODES.index(tuple(req.goal))
    best: list[int | None] = [None]

    def dfs(node: int, k: int) -> None:
        if best[0] is not None and k >= best[0]:
            return
        if node == goal and hover_ok(node, k):
            best[0] = k
            return
        if k == STEPS:
            return
        for nxt in neighbours(node):
            if edge_ok(node, nxt, k):
                dfs(nxt, k + 1)

    dfs(start, 0)
    return best[0]


node = st.integers(0, NX * NY - 1)


@st.composite
def scenes(draw):
    """Start, goal, and one or two peers crossing the grid (never parked on the start or the goal)."""
    start, goal = draw(node), draw(node)
    others = st.sampled_from([n for n in range(NX * NY) if n not in (start, goal)])
    t = S.T0
    peers = []
    for i in range(draw(st.integers(1, 2))):
        a = NODES[draw(others)]
        b = NODES[draw(others)]
        v = draw(st.sampled_from([0.25, 0.5]))
        age = draw(st.sampled_from([0.0, 0.0, 0.4, 1.0, 2.0]))
        t_start = t - age + draw(st.sampled_from([0.0, 1.0, 3.0]))
        duration = max(np.abs(np.subtract(b, a)).max() / v, 0.5)
        peers.append(
            S.peer(f"p{i}", draw(st.integers(0, 3)), [t_start, t_start + duration], [a, b], made_at=t - age, speed=v,
                   teb=TEB, radius=RADIUS, alive=draw(st.sampled_from([True, True, True, False])),
                   max_growth_s=draw(st.sampled_from([0.5, 1.5]))),
        )
    return start, goal, tuple(peers)


@settings(max_examples=int(__import__("os").environ.get("PLANNER_EXAMPLES", "60")), deadline=None)
@given(scenes())
def test_finds_a_plan_whenever_brute_force_does(scene):
    start, goal, peers = scene
    req = S.request(S.T0, NODES[start], NODES[goal], priority=2, speed=SPEED, teb=TEB, radius=RADIUS, peers=peers)
    expected = brute_force(req, CFG)
    result = PLANNER.plan(req)
    if result.status == "ok":
        assert not check_plan(req, result.plan, CFG)
        arrival = round((result.plan.trajectory.end_time - S.T0) / DT)
        if expected is not None:
            assert arrival <= expected
        event("planner as fast as brute force" if arrival == expected else f"brute force: {expected}, planner {arrival}")
        direct = int(np.abs(np.subtract(NODES[start], NODES[goal])).max() / CFG.resolution_m + 0.5)
        event("peers forced a wait or detour" if arrival > direct else "straight there")
    else:
        event(f"no plan: {result.reason}")
        assert expected is None, f"brute force found a {expected}-step plan, the planner: {result.reason}"


def test_brute_force_is_not_vacuous():
    # a wall of peers' possible positions: brute force and planner agree that waiting is needed
    blocker = S.peer("b", 0, [S.T0, S.T0 + 4.0], [NODES[5], NODES[5]], speed=0.5, teb=TEB, radius=RADIUS)
    req = S.request(S.T0, NODES[4], NODES[6], priority=1, speed=SPEED, teb=TEB, radius=RADIUS, peers=(blocker,))
    expected = brute_force(req, CFG)
    result = PLANNER.plan(req)
    assert expected is not None and expected >= 2
    assert result.status == "ok"
    assert round((result.plan.trajectory.end_time - S.T0) / DT) == expected
