"""Who is who in a fleet: one identity (certificate common name) per process.

| identity | process | role |
|---|---|---|
| ``robot-<id>`` | ``scaffold robot --id <id>`` | robot |
| ``lab`` | ``scaffold sim`` (the simulated lab) | lab |
| ``mocap`` | ``scaffold mocap`` (the real mocap bridge) | mocap |
| ``recorder`` | ``scaffold record`` | recorder |
| ``monitor`` | read-only watchers: ``scaffold launch``'s progress, dashboards | monitor |
| ``operator-<name>`` | ``scaffold command`` run by ``<name>`` | operator |
| ``router`` | the fleet's zenoh router(s) | router |

The operators are the fleet file's ``[zenoh.tls] operators``. The fleet file
(robots, operators) fixes the set, so the router's access-control rules and
``scaffold keys init`` derive the same list from it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from scaffold_agents.runtime.config import Fleet

Role = Literal["robot", "lab", "mocap", "recorder", "monitor", "operator", "router"]
FIXED: tuple[tuple[str, Role], ...] = (
    ("router", "router"), ("lab", "lab"), ("mocap", "mocap"), ("recorder", "recorder"), ("monitor", "monitor"),
)


@dataclass(frozen=True)
class Identity:
    name: str
    role: Role
    robot_id: str | None = None  # for role "robot"
    operator: str | None = None  # for role "operator": the name its commands carry as sender


def robot_identity(robot_id: str) -> str:
    return f"robot-{robot_id}"


def operator_identity(name: str) -> str:
    return f"operator-{name}"


def operators(fleet: Fleet) -> list[str]:
    tls = fleet.zenoh.tls
    return list(tls.operators) if tls is not None else ["console"]


def fleet_identities(fleet: Fleet, extra_operators: Sequence[str] = ()) -> list[Identity]:
    """Every identity of ``fleet``: the fixed ones, one per robot, one per operator."""
    out = [Identity(name, role) for name, role in FIXED]
    out += [Identity(robot_identity(r.id), "robot", r.id) for r in fleet.robots]
    names = operators(fleet) + [n for n in extra_operators if n not in operators(fleet)]
    out += [Identity(operator_identity(n), "operator", operator=n) for n in names]
    return out

