"""A gone peer as the robot's planner sees it: growing while it may still fly, fixed once it lies dead."""

from __future__ import annotations

import pytest

from scaffold_agents.eval.drone_link import SimDroneLink
from scaffold_agents.eval.episode import SimClock
from scaffold_agents.eval.network import LinkModel, SimNetwork
from scaffold_agents.robot.blocks import build_blocks
from scaffold_agents.robot.node import DEAD_DRONE_GROWTH_S, RobotNode
from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import load_fleet
from scaffold_agents.sim.core import SimCore
from tests.fleets import ROOT

T0 = 1_700_000_000.0


@pytest.fixture(scope="module")
def node():
    fleet = load_fleet(ROOT / "deploy" / "pair.toml")
    clock = SimClock(T0)
    network = SimNetwork({r.id: LinkModel(0.0, 0.0, 0.0) for r in fleet.robots}, seed=1)
    core = SimCore(fleet, T0)
    return RobotNode(fleet, "cf2", clock=clock, bus=network.bus("cf2", clock),
                     link=SimDroneLink(core.firmware("cf2"), clock), blocks=build_blocks(fleet, "cf2"))


def _gone_cf1(node: RobotNode, lost_at: float, pose_t: float, position, velocity=(0.0, 0.0, 0.0)):
    node.on_liveliness(keys.alive(node.fleet.name, "cf1"), True)
    node.clock.t = lost_at
    node.on_liveliness(keys.alive(node.fleet.name, "cf1"), False)
    node.peers.on_pose(wire.Pose(body="cf1", t=pose_t, position=position, velocity=velocity))
    return node._peer_plan(_cf1(node))


def _cf1(node: RobotNode):
    return next(p for p in node.peers.snapshot() if p.robot_id == "cf1")


def test_a_drone_just_lost_may_still_fly_for_its_watchdog_time(node):
    seen = _gone_cf1(node, T0 + 10.0, T0 + 10.0 + DEAD_DRONE_GROWTH_S - 0.1, (4.0, 3.0, 0.02))
    assert not seen.alive and seen.max_growth_s == DEAD_DRONE_GROWTH_S


def test_a_drone_lying_still_after_its_watchdog_time_stays_where_it_lies(node):
    seen = _gone_cf1(node, T0 + 20.0, T0 + 20.0 + DEAD_DRONE_GROWTH_S + 0.1, (4.0, 3.0, 0.02))
    assert not seen.alive and seen.max_growth_s == 0.0


@pytest.mark.parametrize("position, velocity", [
    ((4.0, 3.0, 1.0), (0.0, 0.0, 0.0)),  # still in the air: its motors run, whatever liveliness says
    ((4.0, 3.0, 0.02), (0.3, 0.0, 0.0)),  # moving on the floor: not dead
])
def test_a_gone_drone_that_is_not_lying_still_keeps_growing(node, position, velocity):
    seen = _gone_cf1(node, T0 + 30.0, T0 + 40.0, position, velocity)
    assert seen.max_growth_s == DEAD_DRONE_GROWTH_S


def test_a_second_loss_report_does_not_restart_or_advance_the_clock(node):
    _gone_cf1(node, T0 + 50.0, T0 + 50.0, (4.0, 3.0, 0.02))
    node.clock.t = T0 + 52.0
    node.on_liveliness(keys.alive(node.fleet.name, "cf1"), False)  # repeated news of the same loss
    assert _cf1(node).lost_at == T0 + 50.0


def test_a_drone_found_lying_still_stays_so_through_its_mocap_velocity_noise_until_it_moves(node):
    lost_at = T0 + 60.0
    rest = (4.0, 3.0, 0.02)
    first = _gone_cf1(node, lost_at, lost_at + DEAD_DRONE_GROWTH_S + 0.1, rest)
    assert first.max_growth_s == 0.0
    t = lost_at + DEAD_DRONE_GROWTH_S + 0.2
    # The velocity of a drone at rest is the slope of noisy positions: over 0.05 m/s in a fifth of
    # the frames (1 mm noise, 0.05 s window). Those frames must not make it grow back.
    for i, (offset, speed) in enumerate([(0.001, 0.09), (-0.002, 0.03), (0.002, 0.12), (0.0, 0.07)]):
        node.peers.on_pose(wire.Pose(body="cf1", t=t + 0.01 * i, position=(4.0 + offset, 3.0, 0.02),
                                     velocity=(speed, 0.0, 0.0)))
        assert node._peer_plan(_cf1(node)).max_growth_s == 0.0, f"frame {i}: the resting drone grew back"
    # Pushed (or moving again) beyond RESTING_DRIFT_M from where it was found: it grows again.
    node.peers.on_pose(wire.Pose(body="cf1", t=t + 0.1, position=(4.1, 3.0, 0.02), velocity=(0.3, 0.0, 0.0)))
    assert node._peer_plan(_cf1(node)).max_growth_s == DEAD_DRONE_GROWTH_S
