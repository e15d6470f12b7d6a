"""How a robot runs, wherever it runs: ``scaffold robot`` (wall clock, zenoh, cflib) and the fast-time harness
(simulated clock, network and drone) both drive a :class:`~scaffold_agents.robot.node.RobotNode` with these.

- the start: subscribe, a first status, then "connecting" until the drone link is up (:func:`bring_up`);
- the loops: a tracking loop and a planning loop (a planning cycle, then the status), each on an absolute
  schedule where a tick that overruns is not made up: the next one starts when it ends (:class:`Schedule`,
  :func:`planning_step`);
- the end: a run is over once every robot's mission has ended (:func:`missions_ended`); a stop signal in
  flight lands the robot where it is first (:func:`land_on_signal`).

What stays with each caller is its wiring: threads, signals and the link's reconnection in
:mod:`scaffold_agents.robot.process`, the event loop and the simulated lab in :mod:`scaffold_agents.eval.episode`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

from scaffold_agents.robot.mission import MISSION_ENDED, NOTHING_TO_LAND, MissionMode
from scaffold_agents.robot.node import RobotNode
from scaffold_agents.runtime.config import Fleet


def bring_up(node: RobotNode) -> None:
    """A robot's start before its drone link connects: its subscriptions, a first status, then 'connecting'."""
    node.start()
    node.status_tick(force=True)
    node.mission.mode = MissionMode.CONNECTING


def tracking_period_s(fleet: Fleet) -> float:
    return 1.0 / fleet.timing.tracking_rate_hz


def planning_period_s(fleet: Fleet) -> float:
    return 1.0 / fleet.timing.planning_rate_hz


@dataclass
class Schedule:
    """A loop's absolute schedule: a tick every ``period_s`` from ``next_s`` on.

    A tick that overruns its period is not made up (no burst of ticks to catch up): the
    next one is due when the late one ended.
    """

    period_s: float
    next_s: float

    def due(self, now: float) -> bool:
        return self.next_s <= now

    def ticked(self, ended_s: float) -> None:
        """The tick due at ``next_s`` ended at ``ended_s``: when the next one is due."""
        self.next_s += self.period_s
        if self.next_s < ended_s:
            self.next_s = ended_s


def planning_step(node: RobotNode, after_cycle: Callable[[], None] | None = None) -> None:
    """One tick of the planning loop: the planning cycle (which publishes its plan), then the status.

    ``after_cycle`` runs between the two (the harness takes the cycle's compute time there,
    so that the plan leaves late and the status does not).
    """
    node.planning_tick()
    if after_cycle is not None:
        after_cycle()
    node.status_tick()


def missions_ended(nodes: Iterable[RobotNode]) -> bool:
    """Every robot's mission is over (landed, e-stopped or failed): the run is."""
    return all(node.mission.mode in MISSION_ENDED for node in nodes)


def land_on_signal(node: RobotNode) -> bool:
    """A stop signal: land where the robot is, unless it has nothing to land. True if a landing began."""
    if node.mission.mode in NOTHING_TO_LAND:
        return False
    node.land_here()
    return True
