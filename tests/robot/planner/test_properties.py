"""Random scenes: whatever the planner returns, the independent dense-time checker accepts.

A scene is a random arena with boxes, a robot (random TEB, radius, speed,
take-off from the floor or start in the air, land on a pad or stop in the
air), up to three peers with random plans of random age (some gone, some
dead, some with capped growth), up to three walking humans with real
Gaussian risk, and sometimes a previous plan to splice onto. "ok" plans must
pass every check, humans included (also for a risk function that, like the
real grid predictor, dips at its step instants); "escape" plans every deterministic check;
"failed" results must still carry a reason and a flyable hold that keeps the
commitment. Nothing may raise.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from scaffold_agents.robot.planner.checker import check_plan
from scaffold_agents.robot.planner.planner import TrajectoryPlanner
from scaffold_agents.robot.planner.problem import PlannerConfig
from tests.robot.planner import scenes as S

_PLANNERS: dict[PlannerConfig, TrajectoryPlanner] = {}


def planner_for(cfg: PlannerConfig) -> TrajectoryPlanner:
    if cfg not in _PLANNERS:
        _PLANNERS[cfg] = TrajectoryPlanner(cfg)
    return _PLANNERS[cfg]


@st.composite
def scenes(draw):
    size = (draw(st.sampled_from([5.0, 6.5, 8.0])), draw(st.sampled_from([4.0, 5.5])), 2.5)
    res = draw(st.sampled_from([0.5, 0.4, 0.25]))
    z_levels = draw(st.sampled_from([1, 1, 2, 3, 5]))
    u = lambda lo, hi: draw(st.floats(lo, hi, allow_nan=False))  # noqa: E731
    obstacles = []
    for _ in range(draw(st.integers(0, 3))):
        x, y = u(0.5, size[0] - 1.0), u(0.5, size[1] - 1.0)
        w, d = u(0.3, 1.8), u(0.3, 1.8)
        top = draw(st.sampled_from([2.5, 0.5]))
        obstacles.append(((x, y, 0.0), (min(x + w, size[0]), min(y + d, size[1]), top)))
    cfg = S.config(size, tuple(obstacles), resolution_m=res, z_levels=z_levels, flight_height_m=1.0,
                   peers_may_stop=draw(st.booleans()), clock_skew_bound_s=draw(st.sampled_from([0.0, 0.0, 0.05])))
    teb = np.array([u(0.08, 0.25), u(0.08, 0.25), u(0.08, 0.2)])
    radius = u(0.04, 0.12)
    speed = u(0.3, 0.6)
    t = S.T0
    start = (u(0.5, size[0] - 0.5), u(0.5, size[1] - 0.5), draw(st.sampled_from([0.0, 1.0])))
    goal = (u(0.5, size[0] - 0.5), u(0.5, size[1] - 0.5), draw(st.sampled_from([0.0, 1.0])))
    peers = []
    for i in range(draw(st.integers(0, 3))):
        v_j = u(0.2, 0.6)
        age = u(0.0, 2.2)
        made = t - age
        n = draw(st.integers(1, 4))
        points = [(u(0.3, size[0] - 0.3), u(0.3, size[1] - 0.3), u(0.3, 1.6)) for _ in range(n)]
        times = [made]
        for a, b in zip(points, points[1:]):
            times.append(times[-1] + max(np.abs(np.subtract(b, a)).max() / v_j, 0.1) * u(1.0, 2.0))
        peers.append(
            S.peer(
                f"p{i}", draw(st.integers(0, 4)), times, points, made_at=made, speed=v_j,
                teb=np.full(3, u(0.08, 0.25)), radius=u(0.04, 0.12),
                alive=draw(st.sampled_from([True, True, True, False])),
                max_growth_s=draw(st.sampled_from([None, None, 1.0, 4.0])),
            )
        )
    walkers = []
    for _ in range(draw(st.integers(0, 3))):
        heading = u(0, 2 * np.pi)
        walk = u(0.0, 1.3)
        walkers.append(
            S.Walker((u(0, size[0]), u(0, size[1])), (walk * np.cos(heading), walk * np.sin(heading)), t,
                     sigma=u(0.15, 0.5), weight=u(0.2, 1.0))
        )
    kind = draw(st.sampled_from(["smooth", "stepped"]))
    risk = None
    if walkers:
        # "stepped" behaves in time like the real grid predictor (see scenes.SteppedRisk)
        risk = S.WalkerRisk(walkers) if kind == "smooth" else S.SteppedRisk(walkers, reach=cfg.human_speed_mps)
    per_human = risk.per_human if risk is not None and draw(st.booleans()) else None
    splice = draw(st.sampled_from([None, 0.1, 0.35]))
    return cfg, teb, radius, speed, start, goal, tuple(peers), (risk, per_human), splice


@settings(max_examples=int(__import__("os").environ.get("PLANNER_EXAMPLES", "120")), deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(scenes())
def test_every_plan_passes_the_dense_time_checker(scene):
    cfg, teb, radius, speed, start, goal, peers, (risk, per_human), splice = scene
    planner = planner_for(cfg)
    previous = None
    t = S.T0
    if splice is not None:
        first = planner.plan(S.request(t - splice, start, goal, priority=2, speed=speed, teb=teb, radius=radius,
                                       peers=peers, risk=risk, per_human=per_human))
        if first.status != "failed":
            previous = first.plan
    req = S.request(t, start, goal, priority=2, speed=speed, teb=teb, radius=radius, peers=peers, risk=risk,
                    previous=previous, per_human=per_human)
    result = planner.plan(req)
    event(f"status={result.status}: {result.outcome.value}")
    assert result.plan is not None
    assert result.reason
    if result.status == "ok":
        violations = check_plan(req, result.plan, cfg)
        assert result.reaches_goal
        assert np.allclose(result.plan.trajectory.final_position, goal)
    elif result.status == "escape":
        assert result.relaxed and set(result.relaxed) <= {"humans", "priority"}
        violations = check_plan(req, result.plan, cfg, check_humans="humans" not in result.relaxed,
                                check_priority="priority" not in result.relaxed)
    else:
        violations = [v for v in check_plan(req, result.plan, cfg, check_humans=False) if v.kind in ("start", "commitment", "speed")]
    assert not violations, "\n".join(map(str, violations)) + f"\nstatus {result.status}: {result.reason}"
