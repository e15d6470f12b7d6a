"""The node's state between its threads, and what it keeps.

The tracking thread never flies a new plan with the old plan's tube (or flight flag):
``RobotNode._apply`` runs on the planning thread and the tracking thread reads the
plan in force without the node's lock, so a tracking tick may run between any two
statements of ``_apply``. The node below runs one tracking tick after every attribute
assignment ``_apply`` makes, the places where the tracking thread can see the node's
state change: each of those ticks must see a plan together with the tube published
with it.
"""

from __future__ import annotations

import numpy as np
import pytest

from scaffold_agents.eval.drone_link import SimDroneLink
from scaffold_agents.eval.episode import SimClock
from scaffold_agents.eval.network import LinkModel, SimNetwork
from scaffold_agents.robot.blocks import build_blocks
from scaffold_agents.robot.mission import MissionMode
from scaffold_agents.robot.node import COMMAND_LOG_LENGTH, RobotNode
from scaffold_agents.robot.planner.problem import Plan
from scaffold_agents.robot.planner.trajectory import Trajectory
from scaffold_agents.robot.planning import PlanningInputs, PlanningOutputs
from scaffold_agents.robot.runner import land_on_signal
from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import load_fleet
from scaffold_agents.runtime.transport import Received
from scaffold_agents.sim.core import SimCore
from tests.fleets import ROOT

T0 = 1_700_000_000.0
WHERE = np.array([2.0, 2.0, 1.0])  # the drone hovers here
# Two plans published one after the other; each is inside its own tube, neither inside the other's.
NEAR = (WHERE, (0.01, 0.01, 0.01))  # the reference on the drone, a tight tube
FAR = (WHERE + [0.5, 0.0, 0.0], (1.0, 1.0, 1.0))  # the reference 0.5 m away, a wide tube


class TicksWhileSwapping(RobotNode):
    """A node whose tracking thread runs right after each assignment the planning thread's ``_apply`` makes."""

    def __setattr__(self, name: str, value) -> None:
        super().__setattr__(name, value)
        if self.__dict__.get("_tick_on_assign") and not self.__dict__.get("_in_tick"):
            object.__setattr__(self, "_in_tick", True)
            try:
                self.tracking_tick()
                self.ticks_mid_swap += 1
            finally:
                object.__setattr__(self, "_in_tick", False)

    def _apply(self, outputs, now, goal) -> None:
        object.__setattr__(self, "_tick_on_assign", True)
        try:
            super()._apply(outputs, now, goal)
        finally:
            object.__setattr__(self, "_tick_on_assign", False)


def _scripted(plans):
    """A planning function that publishes ``plans`` (reference, tube) in turn, each a flight."""
    queue = list(plans)

    def planning(inputs: PlanningInputs) -> PlanningOutputs:
        reference, teb = queue.pop(0)
        plan = Plan(Trajectory.hover(inputs.t_now, reference), inputs.t_now, inputs.t_now + 1.0)
        return PlanningOutputs(plan=plan, state="nominal", is_flight=True, teb_m=teb)

    return planning


@pytest.fixture
def node() -> TicksWhileSwapping:
    fleet = load_fleet(ROOT / "deploy" / "pair.toml")
    clock = SimClock(T0)
    network = SimNetwork({r.id: LinkModel(0.0, 0.0, 0.0) for r in fleet.robots}, seed=1)
    core = SimCore(fleet, T0)
    node = TicksWhileSwapping(fleet, "cf1", clock=clock, bus=network.bus("cf1", clock),
                              link=SimDroneLink(core.firmware("cf1"), clock),
                              blocks=build_blocks(fleet, "cf1", planning=_scripted([NEAR, FAR])))
    node.ticks_mid_swap = 0
    node.mission.mode = MissionMode.FLYING
    node.mission.goal = (6.0, 5.0, 0.0)  # far away: no landing
    key = keys.mocap(fleet.name, "cf1")
    pose = wire.Pose(body="cf1", t=T0, position=tuple(WHERE), velocity=(0.0, 0.0, 0.0))
    node.on_mocap(Received(key=key, parsed=keys.parse(key), message=pose, received_at=T0, source_timestamp=None))
    return node


def test_no_tracking_tick_pairs_a_new_plan_with_the_old_tube(node):
    node.planning_tick()  # NEAR in force
    node.planning_tick()  # NEAR -> FAR, with tracking ticks at every step of the swap
    assert node.ticks_mid_swap >= 2, "the hook must have run ticks during the swaps"
    assert node.mission.mode == MissionMode.FLYING  # every tick tracked (no hold, no landing)
    assert node.counters.teb_violations == 0, "a tick checked the new plan against the old plan's tube"
    node.tracking_tick()
    assert np.allclose(node._tracking_error, [-0.5, 0.0, 0.0])  # FAR is in force: the test saw the swap


def test_the_command_log_keeps_the_last_commands_only(node):
    key = keys.command(node.fleet.name, "cf1", "op")
    for seq in range(COMMAND_LOG_LENGTH + 50):
        command = wire.Command(target="cf1", action="takeoff", sender="op", t=T0, seq=seq)
        node.on_command(Received(key=key, parsed=keys.parse(key), message=command, received_at=T0,
                                 source_timestamp=None))
    assert len(node.command_log) == COMMAND_LOG_LENGTH
    assert "(seq 50)" in node.command_log[0] and f"(seq {COMMAND_LOG_LENGTH + 49})" in node.command_log[-1]
    assert node.counters.commands_accepted == COMMAND_LOG_LENGTH + 50


def test_a_stop_signal_lands_a_flying_robot_where_it_is_and_leaves_a_grounded_one(node):
    assert land_on_signal(node)
    assert node.mission.goal == (WHERE[0], WHERE[1], 0.0)
    node.mission.mode = MissionMode.GROUNDED
    node.mission.goal = (6.0, 5.0, 0.0)
    assert not land_on_signal(node) and node.mission.goal == (6.0, 5.0, 0.0)
