"""The pieces the baselines and the ablation swap in: CV predictor, ORCA cycle, fresh-plan peers, drone link."""

from __future__ import annotations

import numpy as np
import pytest

from scaffold_agents.eval.constant_velocity import ConstantVelocityPredictor
from scaffold_agents.eval.drone_link import SimDroneLink
from scaffold_agents.eval.episode import SimClock
from scaffold_agents.eval.orca import OrcaCycle
from scaffold_agents.human_pred.predictor import InvalidObservation, PredictionModel
from scaffold_agents.human_pred.risk import CollisionRisk
from scaffold_agents.robot.planner.peer_model import peer_obstacles
from scaffold_agents.robot.planner.problem import PeerPlan, PlannerConfig
from scaffold_agents.robot.planner.trajectory import Trajectory
from scaffold_agents.robot.planning import OwnPose, PlanningInputs
from scaffold_agents.runtime.config import parse_fleet
from scaffold_agents.sim.core import SimCore
from tests.fleets import ROOT

T0 = 1_700_000_000.0


@pytest.fixture(scope="module")
def model():
    return PredictionModel((0.0, 0.0), (10.0, 8.0), [], [(9.5, 4.0), (0.5, 4.0)], [0.1, 1.0, 10.0],
                           resolution_m=0.25, horizon_s=2.0, time_step_s=0.1)


def test_constant_velocity_walks_the_line_and_keeps_its_mass(model):
    predictor = ConstantVelocityPredictor(model, "h1")
    for k in range(30):  # 1.0 m/s along +x, observed at 100 Hz
        predictor.observe(T0 + 0.01 * k, (2.0 + 0.01 * k, 4.0))
    assert np.allclose(predictor.velocity(), (1.0, 0.0), atol=1e-9)
    prediction = predictor.predict(T0 + 0.29)
    sums = prediction.occupancy.sum(axis=(1, 2)) + prediction.leaked
    assert np.allclose(sums, 1.0, atol=1e-5)
    risk = CollisionRisk([prediction])
    t_obs = prediction.observed_at
    ahead = risk.probability(np.array([[2.29 + 1.5, 4.0]]), np.array([t_obs + 1.5]), np.array([0.2, 0.2]))
    behind = risk.probability(np.array([[2.29 - 1.0, 4.0]]), np.array([t_obs + 1.5]), np.array([0.2, 0.2]))
    assert ahead[0] > 0.99 and behind[0] == 0.0
    with pytest.raises(InvalidObservation):
        predictor.observe(T0, (2.0, 4.0))  # back in time


def test_fresh_plan_ablation_drops_the_growth_for_age():
    config = PlannerConfig((0, 0, 0), (10, 8, 3))
    trajectory = Trajectory.from_waypoints([T0, T0 + 10], [[1, 1, 1], [5, 1, 1]])
    peer = PeerPlan("cf1", 0, trajectory, np.full(3, 0.2), 0.1, 0.4, made_at=T0, committed_until=T0 + 0.6)
    t_now = T0 + 0.8  # the plan is 0.8 s old: past its commitment
    aware = peer_obstacles(peer, 1, np.full(3, 0.3), config, t_now, t_now + 0.6, t_now + 5)
    fresh = peer_obstacles(peer, 1, np.full(3, 0.3), PlannerConfig((0, 0, 0), (10, 8, 3), age_inflation=False),
                           t_now, t_now + 0.6, t_now + 5)
    for boxes in (aware, fresh):
        assert [b.kind for b in boxes] == ["commit", "tube"]
    lo, hi = aware[0].at(np.array([t_now + 0.5]))
    assert (hi - lo)[0, 0] > 2 * 0.4 * 0.6  # grown by the speed limit since its commitment ended
    lo, hi = fresh[0].at(np.array([t_now + 0.5]))
    assert np.allclose(lo, hi) and np.allclose(lo[0], trajectory.position_at(t_now + 0.5))
    lo, hi = fresh[1].at(np.array([t_now + 2.0]))
    assert np.allclose(lo, hi)  # the STP tube is not inflated either


def _orca_inputs(t, position, goal, peers=(), observations=None):
    return PlanningInputs(t_now=t, mode="flying", wants_flight=True, goal=goal,
                          pose=OwnPose(t, tuple(position), (0.0, 0.0, 0.0)), pose_age_s=0.005,
                          observations=observations or {}, peers=tuple(peers))


def test_orca_climbs_then_heads_for_the_goal_and_gives_way():
    fleet = parse_fleet((ROOT / "deploy" / "pair.toml").read_text())
    teb = lambda age, blind: np.array([0.24, 0.24, 0.22])  # noqa: E731
    orca = OrcaCycle(fleet, "cf1", teb)
    out = orca.run(_orca_inputs(T0, (1.0, 1.0, 0.0), (7.0, 1.0, 0.0)))
    assert out.is_flight and np.allclose(out.plan.trajectory.final_position, (1.0, 1.0, 1.0))
    t = out.plan.trajectory.end_time
    free = orca.run(_orca_inputs(t, (1.0, 1.0, 1.0), (7.0, 1.0, 0.0))).plan.trajectory.velocity_at(t)
    assert free[0] == pytest.approx(0.4, abs=1e-3) and abs(free[1]) < 1e-3
    orca2 = OrcaCycle(fleet, "cf1", teb)
    orca2.run(_orca_inputs(T0, (1.0, 1.0, 0.0), (7.0, 1.0, 0.0)))
    oncoming = PeerPlan("cf2", 1, Trajectory.from_waypoints([t, t + 10], [[2.5, 1.05, 1.0], [-1.5, 1.05, 1.0]]),
                        np.full(3, 0.24), 0.1, 0.4, made_at=t, committed_until=t + 0.6)
    dodge = orca2.run(_orca_inputs(t, (1.0, 1.0, 1.0), (7.0, 1.0, 0.0), [oncoming])).plan.trajectory.velocity_at(t)
    assert abs(dodge[1]) > 0.01 or dodge[0] < 0.39  # it changes course for a robot coming head on


def test_drone_link_speaks_cflib_packets_to_the_firmware():
    fleet = parse_fleet((ROOT / "deploy" / "pair.toml").read_text())
    core = SimCore(fleet, T0)
    clock = SimClock(T0)
    link = SimDroneLink(core.firmware("cf1"), clock)
    assert link.health().connected and link.health().battery_v > 3.5
    link.send_extpose((1.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0))
    link.send_setpoint(0.0, 0.0, 0.0, 0)  # the thrust lock
    z0 = float(core.drones.truth.position[0, 2])
    for k in range(1, 101):  # full thrust for a second
        clock.t = T0 + 0.01 * k
        link.send_setpoint(0.0, 0.0, 0.0, 50000)
        core.advance(clock.t)
    assert core.drones.truth.position[0, 2] > z0 + 0.5
    assert link.port.refused == 0 and link.port.packets == 102
    link.emergency_stop()
    core.advance(clock.t + 0.1)
    assert core.firmware("cf1").supervisor_info() & (1 << 6)  # locked after the e-stop
    assert core.drones.thrust_command[0] == 0.0
