"""A blind landing in a steady wind: the motors stop on the floor, not where the estimate says it is.

The node flies the emulated firmware in process (cflib's packet builders into
sim.firmware, the lab's physics and estimator): the drone hovers at 1 m, its
mocap stops, and a wind the IMU cannot feel (the d_v term, steady here at three
quarters of the robot type's bound) blows it up or down for the whole descent.
"""

from __future__ import annotations

import numpy as np
import pytest
from cflib.crazyflie.high_level_commander import HighLevelCommander

from scaffold_agents.eval.drone_link import SimDroneLink
from scaffold_agents.eval.episode import SimClock
from scaffold_agents.eval.network import LinkModel, SimNetwork
from scaffold_agents.robot.blocks import build_blocks
from scaffold_agents.robot.mission import MissionMode
from scaffold_agents.robot.node import RobotNode
from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import load_fleet
from scaffold_agents.runtime.transport import Received
from scaffold_agents.sim.core import SimCore
from tests.fleets import ROOT

T0 = 1_700_000_000.0
DT = 0.01


class SteadyWind:
    """Stands in for the lab's gusts (sim.physics.Gusts.sample): one d_v for every drone, no d_a."""

    def __init__(self, n: int, d_v: np.ndarray) -> None:
        self.d_v, self.d_a = np.tile(d_v, (n, 1)), np.zeros((n, 3))

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        return self.d_v, self.d_a


def _no_planning(inputs):
    raise AssertionError("a blind drone plans nothing the tracker flies")


def _fly_blind(vertical_wind_mps: float) -> tuple[float, float, float]:
    """(truth z when the motors stopped, seconds blind by then, the estimate's z then)."""
    fleet = load_fleet(ROOT / "deploy" / "pair.toml")
    clock = SimClock(T0)
    core = SimCore(fleet, T0)
    link = SimDroneLink(core.firmware("cf1"), clock)
    bus = SimNetwork({"cf1": LinkModel(0.0, 0.0, 0.0)}, seed=1).bus("cf1", clock)
    node = RobotNode(fleet, "cf1", clock=clock, bus=bus, link=link,
                     blocks=build_blocks(fleet, "cf1", planning=_no_planning))
    start = np.array(fleet.robot("cf1").start)
    core.drones.gusts = SteadyWind(core.drones.truth.n, np.zeros(3))  # calm for the take-off
    HighLevelCommander(link.port).takeoff(1.0, 2.0)
    core.advance(T0 + 3.0)
    hover = core.drones.truth.position[0].copy()
    assert hover[2] == pytest.approx(1.0, abs=0.05) and np.allclose(hover[:2], start[:2], atol=0.05)
    clock.t = core.t
    key = keys.mocap(fleet.name, "cf1")  # the last pose the robot ever gets
    pose = wire.Pose(body="cf1", t=clock.t, position=tuple(hover), velocity=(0.0, 0.0, 0.0))
    node.on_mocap(Received(key=key, parsed=keys.parse(key), message=pose, received_at=clock.t, source_timestamp=None))
    node.mission.mode = MissionMode.FLYING
    blind_from = clock.t
    core.drones.gusts = SteadyWind(core.drones.truth.n, np.array([0.0, 0.0, vertical_wind_mps]))
    while node.mission.mode != MissionMode.GROUNDED:
        assert clock.t - blind_from < 30.0, "the blind descent never ended"
        clock.t += DT
        core.advance(clock.t)
        node.tracking_tick()
    return float(core.drones.truth.position[0, 2]), clock.t - blind_from, float(core.drones.estimator.position[0, 2])


@pytest.mark.parametrize("direction", [+1.0, -1.0], ids=["blown_up", "blown_down"])
def test_a_blind_landing_stops_the_motors_on_the_floor(direction):
    fleet = load_fleet(ROOT / "deploy" / "pair.toml")
    wind = 0.75 * fleet.robot_type("cf1").disturbance_velocity_mps * direction
    truth_z, blind_s, estimate_z = _fly_blind(wind)
    # On the floor when the motors stopped: the estimate off by the wind's drift, the truth down.
    assert truth_z < 0.02, (truth_z, estimate_z, blind_s)
    assert estimate_z == pytest.approx(truth_z - wind * blind_s, abs=0.15)
    if direction < 0:  # met the floor early: stopped at touchdown, not after the whole drift allowance
        assert blind_s < 1.0 + 1.0 / 0.25, blind_s
